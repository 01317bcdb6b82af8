"""Plots of one simulated case over crank angle (like the seed's Fig. 17 and 18)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .model import PATCH_POINTS


def _unwrapped_angle(rec) -> tuple[np.ndarray, float]:
    ch = rec["crank_angle"]
    a = np.unwrap(np.deg2rad(ch.data) / 2.0) * 2.0        # 720-deg period -> 2 pi
    return np.rad2deg(a), ch.fs


def _angle_of(rec, name) -> np.ndarray:
    """Crank angle (deg, cylinder 1, unwrapped from the record start) of each sample of ``name``."""
    ang, fs = _unwrapped_angle(rec)
    ch = rec[name]
    t = np.arange(ch.data.size) / ch.fs
    return np.interp(t, np.arange(ang.size) / fs, ang)


def _cylinders(rec) -> list[int]:
    return sorted({ch.cylinder for n, ch in rec.channels.items() if n.startswith("piston_x_")})


def _per_cycle(ax, ang, y, **kw):
    """Overlay each 720-deg cycle on one 0..720 axis."""
    k = np.floor(ang / 720.0)
    for i, c in enumerate(np.unique(k)):
        sel = k == c
        ax.plot(ang[sel] - 720.0 * c, y[sel], **({"label": kw.pop("label")} if i == 0 and "label" in kw else {}),
                **kw)


def plot_case(rec, outdir) -> list[Path]:
    """Write PNG plots of a simulated recording into ``outdir``; return their paths.

    forces.png: liner reaction per cylinder (major-side points positive, minor
    negative; seed Fig. 17); lateral.png: piston lateral displacement and
    tilt (Fig. 18); pressures.png: cylinder pressures; side_thrust.png: the
    lateral force of each rod on its piston.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    cyls = _cylinders(rec)
    paths = []
    title = f"{rec.engine}, {rec.speed_rpm:g} rpm, {rec.load_Nm:g} N m"

    if cyls and f"film_force_{cyls[0]}_top_major" in rec:
        fig, axes = plt.subplots(len(cyls), 1, figsize=(9, 2.2 * len(cyls)), sharex=True, squeeze=False)
        for ax, c in zip(axes[:, 0], cyls):
            for pt, col in zip(PATCH_POINTS, ("C3", "C1", "C0", "C9")):
                name = f"contact_force_{c}_{pt}"
                f = rec[name].data + rec[f"film_force_{c}_{pt}"].data
                sign = 1.0 if pt.endswith("major") else -1.0
                _per_cycle(ax, _angle_of(rec, name), sign * f / 1e3, color=col, lw=0.8, label=pt)
            ax.set_ylabel(f"cyl {c}\nkN")
            ax.grid(alpha=0.3)
        axes[0, 0].legend(loc="upper right", fontsize=7, ncol=4)
        axes[0, 0].set_title(f"Liner reaction (major +, minor -), {title}")
        axes[-1, 0].set_xlabel("crank angle, deg (0 = cylinder 1 firing TDC)")
        axes[-1, 0].set_xlim(0, 720)
        paths.append(_save(fig, out / "forces.png"))

    if cyls:
        fig, axes = plt.subplots(len(cyls), 1, figsize=(9, 2.2 * len(cyls)), sharex=True, squeeze=False)
        truth = rec.truth or {}
        clear = truth.get("clearance_m", {})
        for ax, c in zip(axes[:, 0], cyls):
            name = f"piston_x_{c}"
            ang = _angle_of(rec, name)
            _per_cycle(ax, ang, rec[name].data * 1e6, color="C0", lw=0.9, label="lateral x")
            cl = clear.get(str(c))
            if cl is not None:
                for s in (1, -1):
                    ax.axhline(s * cl * 1e6, color="k", lw=0.6, ls="--")
            ax.set_ylabel(f"cyl {c}\num")
            ax2 = ax.twinx()
            _per_cycle(ax2, ang, rec[f"piston_tilt_{c}"].data * 1e3, color="C2", lw=0.7, label="tilt")
            ax2.set_ylabel("tilt, mrad", color="C2")
            ax.grid(alpha=0.3)
        axes[0, 0].set_title(f"Piston lateral displacement (+ = major side, dashed = clearance), {title}")
        axes[-1, 0].set_xlabel("crank angle, deg (0 = cylinder 1 firing TDC)")
        axes[-1, 0].set_xlim(0, 720)
        paths.append(_save(fig, out / "lateral.png"))

    pnames = sorted(n for n in rec.channels if n.startswith("pressure_"))
    if pnames:
        fig, ax = plt.subplots(figsize=(9, 3.5))
        for n in pnames:
            _per_cycle(ax, _angle_of(rec, n), rec[n].data / 1e5, lw=0.9, label=n)
        ax.set_ylabel("bar (absolute)")
        ax.set_xlabel("crank angle, deg (0 = cylinder 1 firing TDC)")
        ax.set_xlim(0, 720)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        ax.set_title(f"Cylinder pressures, {title}")
        paths.append(_save(fig, out / "pressures.png"))

    tnames = [f"side_thrust_{c}" for c in cyls if f"side_thrust_{c}" in rec]
    if tnames:
        fig, ax = plt.subplots(figsize=(9, 3.5))
        for n in tnames:
            _per_cycle(ax, _angle_of(rec, n), rec[n].data / 1e3, lw=0.9, label=n)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel("kN (+ = towards major side)")
        ax.set_xlabel("crank angle, deg (0 = cylinder 1 firing TDC)")
        ax.set_xlim(0, 720)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        ax.set_title(f"Side thrust of the rods on the pistons, {title}")
        paths.append(_save(fig, out / "side_thrust.png"))
    return paths


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path

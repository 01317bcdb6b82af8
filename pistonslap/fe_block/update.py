"""Model updating of the block against measured FRFs (EXPERIMENTAL, see below).

Chain: measured accelerance FRFs (one input, several outputs) -> modes
identified with sdypy-EMA (LSCF poles, automatic stabilisation, LSFD
shapes) -> paired with FE modes by MAC -> wall thicknesses fitted by
Gauss-Newton on the paired frequencies (finite-difference sensitivities,
re-meshing each evaluation).

Status: identification and MAC pairing are tested (``tests/test_fe_block_frf_io.py``).
:func:`update_thickness` runs, but with re-meshing at every evaluation it did
NOT recover thicknesses to the issue's 2% on a one-cylinder slice (side wall
and liner +-5% move the modes by < 0.6%, the same size as the re-meshing
noise): it needs a fixed-topology (morphed) mesh. No ``update-block``
command is offered on top of it yet.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..config import ConfigError, replace_path
from .config import Accelerometer, BlockConfig
from .fe import build_full_model
from .frf import full_modes, mac, pair_modes


@dataclass
class ModeSet:
    """Modes at the measurement points: ``freq_hz`` (n,), ``zeta`` (n,), ``shapes`` (n_out, n)."""
    freq_hz: np.ndarray
    zeta: np.ndarray
    shapes: np.ndarray


def with_measurement_points(cfg: BlockConfig, points, axes) -> BlockConfig:
    """``cfg`` with accelerometers ``m1..mk`` at ``points`` (k, 3) along ``axes`` (k, 3)."""
    acc = tuple(Accelerometer(f"m{i + 1}", tuple(map(float, p)), tuple(map(float, a)))
                for i, (p, a) in enumerate(zip(points, axes)))
    return dataclasses.replace(cfg, accelerometers=acc)


def fe_modes(cfg: BlockConfig, layout: dict, fmax_hz: float, n_start: int = 12) -> tuple[ModeSet, dict]:
    """FE modes of the clamped, patched full model up to ``fmax_hz``, shapes at the sensors.

    Returns the modes and ``{'input': (N,), 'full': FullModel}`` helpers.
    """
    full = build_full_model(cfg, layout["bore"], layout["cylinder_spacing"], layout["n_cylinders"],
                            layout["patch_heights_m"])
    k = n_start
    while True:
        f, phi = full_modes(full, k)
        if f[-1] > fmax_hz or k > 200:
            break
        k = int(k * 1.6) + 2
    keep = f <= fmax_hz
    shapes = full.sensor_rows @ phi[:, keep]
    return ModeSet(f[keep], np.zeros(keep.sum()), np.asarray(shapes)), dict(full=full, phi=phi[:, keep])


def synth_accelerance(modes: ModeSet, input_shape: np.ndarray, freq_hz: np.ndarray, zeta: float) -> np.ndarray:
    """Modal-sum accelerance (n_f, n_out) for unit force with mode participation ``input_shape`` (n,)."""
    w = 2 * np.pi * np.asarray(freq_hz)[:, None]
    wk = 2 * np.pi * modes.freq_hz[None, :]
    H = (input_shape[None, :] / (wk ** 2 - w ** 2 + 2j * zeta * wk * w)) @ modes.shapes.T
    return -(w ** 2) * H


def identify_modes(frf: np.ndarray, freq_hz: np.ndarray, lower: float, upper: float,
                   pol_order_high: int = 60, f_tol: float = 0.005, min_stable: int = 6) -> ModeSet:
    """Identify modes from accelerance FRFs (n_f, n_out) with sdypy-EMA.

    Poles come from LSCF at increasing model orders; a pole counts as
    physical where it repeats (frequency within ``f_tol``, damping 0..20%) in
    ``min_stable`` consecutive orders. Shapes are LSFD residues made real.
    """
    try:
        from sdypy import EMA
    except ImportError as e:  # pragma: no cover
        raise ConfigError("sdypy-EMA", None, "installed (pip install sdypy-EMA)") from e
    m = EMA.Model(frf=np.asarray(frf).T, freq=np.asarray(freq_hz), lower=lower, upper=upper,
                  pol_order_high=pol_order_high, frf_form="accelerance")
    m.get_poles(method="lscf", show_progress=False)
    cands = []
    for order in range(min_stable, len(m.all_poles)):
        for p in m.all_poles[order]:
            fn = abs(p) / (2 * np.pi)
            xi = -p.real / abs(p)
            if not (lower < fn < upper and 0 < xi < 0.2):
                continue
            ok = True
            for back in range(1, min_stable):
                prev = m.all_poles[order - back]
                fprev = np.abs(prev) / (2 * np.pi)
                if not np.any(np.abs(fprev / fn - 1) < f_tol):
                    ok = False
                    break
            if ok:
                cands.append(fn)
    if not cands:
        return ModeSet(np.zeros(0), np.zeros(0), np.zeros((frf.shape[1], 0)))
    cands = np.sort(np.array(cands))
    clusters, cur = [], [cands[0]]
    for c in cands[1:]:
        if c / cur[-1] - 1 < f_tol:
            cur.append(c)
        else:
            clusters.append(cur)
            cur = [c]
    clusters.append(cur)
    big = max(len(c) for c in clusters)
    approx = [float(np.median(c)) for c in clusters if len(c) >= max(3, 0.25 * big)]
    m.select_closest_poles(approx, f_window=max(5.0, 0.01 * min(approx)))
    m.get_constants(method="lsfd", whose_poles="own")
    shapes = np.real(m.normal_mode())  # (n_out, n_modes)
    order = np.argsort(m.nat_freq)
    return ModeSet(np.asarray(m.nat_freq)[order], np.asarray(m.nat_xi)[order], shapes[:, order])


def pairing_table(test: ModeSet, fe: ModeSet, min_mac: float = 0.5) -> list[dict]:
    """Rows (test #, f_test, FE #, f_FE, df %, MAC, zeta_test), 1-based mode numbers."""
    rows = []
    for i, j, mv in pair_modes(test.freq_hz, test.shapes, fe.freq_hz, fe.shapes, min_mac=min_mac):
        rows.append(dict(test=i + 1, f_test=float(test.freq_hz[i]), fe=j + 1, f_fe=float(fe.freq_hz[j]),
                         df_pct=float(100 * (fe.freq_hz[j] / test.freq_hz[i] - 1)), mac=mv,
                         zeta_test=float(test.zeta[i]) if len(test.zeta) else float("nan")))
    return rows


@dataclass
class UpdateResult:
    config: BlockConfig
    params: list
    values: np.ndarray
    start: np.ndarray
    history: list
    table_before: list
    table_after: list
    fe_before: ModeSet
    fe_after: ModeSet
    test: ModeSet
    evaluations: int


def update_thickness(cfg: BlockConfig, layout: dict, test: ModeSet, params, *, band_hz=(400.0, 4000.0),
                     min_mac: float = 0.8, rel_step: float = 0.05, max_iter: int = 6, tol: float = 2e-3,
                     bounds_rel=(0.5, 2.0), log=print) -> UpdateResult:
    """Fit geometry fields ``params`` (e.g. ``['geometry.side_wall_thickness']``) so the FE
    modes paired with the test modes in ``band_hz`` match their frequencies.

    Gauss-Newton on log-parameters; residual = relative frequency error of
    each MAC-paired test mode. Sensitivities by forward differences of
    ``rel_step`` (re-meshed each time: steps much smaller than the mesh
    noise would give noisy gradients).
    """
    sel = (test.freq_hz >= band_hz[0]) & (test.freq_hz <= band_hz[1])
    test_b = ModeSet(test.freq_hz[sel], test.zeta[sel], test.shapes[:, sel])
    x0 = np.array([_get(cfg, p) for p in params], float)
    fmax = band_hz[1] * 1.5
    n_eval = [0]

    def evaluate(x):
        c = cfg
        for p, v in zip(params, x):
            c = replace_path(c, p, float(v))
        n_eval[0] += 1
        fe, _ = fe_modes(c, layout, fmax)
        return c, fe

    def residual(fe, pairs_ref=None):
        rows = pairing_table(test_b, fe, min_mac=min_mac)
        if pairs_ref is not None:  # same pairs as at the base point, for consistent differences
            by_test = {r["test"]: r for r in pairing_table(test_b, fe, min_mac=0.3)}
            rows = [by_test.get(r["test"], r) for r in pairs_ref]
        return np.array([r["f_fe"] / r["f_test"] - 1 for r in rows]), rows

    x = x0.copy()
    c, fe = evaluate(x)
    fe_before = fe
    r, rows = residual(fe)
    table_before = rows
    history = [dict(x=x.tolist(), rms_pct=float(100 * np.sqrt(np.mean(r ** 2))), paired=len(rows))]
    log(f"[update] start {dict(zip(params, x))}: {len(rows)} pairs, rms df {history[-1]['rms_pct']:.2f} %")
    for it in range(max_iter):
        J = np.zeros((len(r), len(params)))
        for k in range(len(params)):
            xk = x.copy()
            xk[k] *= 1 + rel_step
            _, fek = evaluate(xk)
            rk, _ = residual(fek, rows)
            J[:, k] = (rk - r) / np.log(1 + rel_step)
        step, *_ = np.linalg.lstsq(J, -r, rcond=None)
        step = np.clip(step, -0.3, 0.3)
        x_new = np.clip(x * np.exp(step), x0 * bounds_rel[0], x0 * bounds_rel[1])
        c_new, fe_new = evaluate(x_new)
        r_new, rows_new = residual(fe_new)
        history.append(dict(x=x_new.tolist(), rms_pct=float(100 * np.sqrt(np.mean(r_new ** 2))),
                            paired=len(rows_new)))
        log(f"[update] iter {it + 1}: {dict(zip(params, np.round(x_new, 6)))}: {len(rows_new)} pairs, "
            f"rms df {history[-1]['rms_pct']:.3f} %")
        moved = np.max(np.abs(np.log(x_new / x)))
        x, c, fe, r, rows = x_new, c_new, fe_new, r_new, rows_new
        if moved < tol:
            break
    return UpdateResult(config=c, params=list(params), values=x, start=x0, history=history,
                        table_before=table_before, table_after=rows, fe_before=fe_before, fe_after=fe,
                        test=test_b, evaluations=n_eval[0])


def _get(cfg, dotted):
    obj = cfg
    for part in dotted.split("."):
        if not hasattr(obj, part):
            raise ConfigError(dotted, None, "a numeric field of the block config, e.g. geometry.side_wall_thickness")
        obj = getattr(obj, part)
    if not isinstance(obj, (int, float)):
        raise ConfigError(dotted, obj, "a numeric field")
    return float(obj)


def unpaired(test: ModeSet, fe: ModeSet, rows: list) -> tuple[list, list]:
    """(unpaired test mode numbers, unpaired FE mode numbers), 1-based."""
    t = sorted(set(range(1, len(test.freq_hz) + 1)) - {r["test"] for r in rows})
    f = sorted(set(range(1, len(fe.freq_hz) + 1)) - {r["fe"] for r in rows})
    return t, f


__all__ = ["ModeSet", "fe_modes", "identify_modes", "pairing_table", "synth_accelerance",
           "update_thickness", "UpdateResult", "with_measurement_points", "mac", "unpaired"]

"""Step 5, show the fit improve: ``report.json``, ``report.html`` and figures.

Files in the output folder (all written atomically):

- ``report.json``: found / unexplained / mismatch / residual / updated_engine
  (plus selection history, timing, alignment notes);
- ``updated_engine.yaml``: the engine with the chosen model physics;
  post-simulation physics (``sensor_resonance``, ``block_mode``: applied to
  ``accel``; ``tacho_offset``: to the simulated crank angle) cannot live in an
  engine file and go to ``post_filters.yaml`` beside it;
- ``report.html`` with ``figures/*.png``: residual maps before/after per
  operating point, envelope overlays (recording, original, updated model),
  harmonic amplitudes and phases, residual per operating point.
"""
from __future__ import annotations

import html
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["write_report"]


from ..atomic import atomic_write_text as _atomic_write

def _savefig(fig, path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=90)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _figures(out: Path, extras) -> list[tuple[str, str]]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    problem = extras["problem"]
    base, after = extras["base"], extras["after"]
    n = len(base)
    labels = problem.op_labels
    f0 = problem.rec_features[0]
    edges = f0.window_edges_deg
    bands = f0.bands_hz
    figs = []
    # residual maps
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    for tag, comps in (("before", base), ("after", after)):
        fig, axs = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.6 * rows), squeeze=False)
        vmax = max(4.0, max(float(np.max(np.abs(c.z))) for c in base))
        for i, c in enumerate(comps):
            ax = axs[i // cols][i % cols]
            im = ax.imshow(c.z, aspect="auto", origin="lower", cmap="RdBu_r", vmin=-vmax, vmax=vmax,
                           extent=[edges[0], edges[-1], -0.5, len(bands) - 0.5])
            ax.set_yticks(range(len(bands)))
            ax.set_yticklabels([f"{lo/1000:g}-{hi/1000:g}k" for lo, hi in bands], fontsize=7)
            ax.set_title(labels[i] + (" (fit)" if i in extras["fit_ops"] else " (held out)"), fontsize=8)
            ax.set_xlabel("crank angle (deg)", fontsize=7)
        for j in range(n, rows * cols):
            axs[j // cols][j % cols].axis("off")
        fig.colorbar(im, ax=axs, shrink=0.8, label="z (recording - model) / sigma")
        p = out / "figures" / f"residual_map_{tag}.png"
        _savefig(fig, p)
        plt.close(fig)
        figs.append((f"Residual map {tag} (crank window x band; red = recording louder)", p.name))
    # envelope overlays and harmonics
    feats_base = problem.features([{}], list(range(n)))[0]
    feats_after = problem.features([extras["model"]], list(range(n)))[0] if extras["model"] else feats_base
    fig, axs = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.6 * rows), squeeze=False)
    for i in range(n):
        ax = axs[i // cols][i % cols]
        r = problem.rec_features[i]
        ax.plot(r.crank_deg, r.envelope_mean, "k", lw=0.8, label="recording")
        ax.plot(r.crank_deg, base[i].gain ** 2 * feats_base[i].envelope_mean, "C0", lw=0.7, label="original model")
        ax.plot(r.crank_deg, after[i].gain ** 2 * feats_after[i].envelope_mean, "C3", lw=0.7,
                label="updated model")
        ax.set_title(labels[i], fontsize=8)
        ax.set_xlabel("crank angle (deg)", fontsize=7)
        if i == 0:
            ax.legend(fontsize=6)
    for j in range(n, rows * cols):
        axs[j // cols][j % cols].axis("off")
    p = out / "figures" / "envelope_overlay.png"
    _savefig(fig, p)
    plt.close(fig)
    figs.append(("Cycle-averaged squared envelope in the common band ((m/s^2)^2)", p.name))
    fig, axs = plt.subplots(2, n, figsize=(3.2 * n, 4.5), squeeze=False)
    for i in range(n):
        for src, f, g, sty in (("recording", problem.rec_features[i], 1.0, "k."),
                               ("original", feats_base[i], base[i].gain ** 2, "C0x"),
                               ("updated", feats_after[i], after[i].gain ** 2, "C3+")):
            amp, ph = f.harmonics(problem.spec.n_harmonics)
            k = np.arange(1, amp.size + 1) / 2.0
            axs[0][i].semilogy(k, np.maximum(amp * g, 1e-30), sty, ms=3, label=src)
            axs[1][i].plot(k, ph, sty, ms=3)
        axs[0][i].set_title(labels[i], fontsize=8)
        axs[1][i].set_xlabel("order (per revolution)", fontsize=7)
    axs[0][0].set_ylabel("amplitude")
    axs[1][0].set_ylabel("phase (deg)")
    axs[0][0].legend(fontsize=6)
    p = out / "figures" / "harmonics.png"
    _savefig(fig, p)
    plt.close(fig)
    figs.append(("Envelope harmonics: amplitude and phase", p.name))
    # harmonic residual map: ln amplitude ratio recording / model, per operating point
    nh = problem.spec.n_harmonics
    fig, axs = plt.subplots(1, 2, figsize=(10, 0.5 * n + 1.8), squeeze=False)
    for ax, tag, feats, comps in ((axs[0][0], "original", feats_base, base),
                                  (axs[0][1], "updated", feats_after, after)):
        m = np.zeros((n, nh))
        for i in range(n):
            ar, _ = problem.rec_features[i].harmonics(nh)
            am, _ = feats[i].harmonics(nh)
            m[i] = np.log(np.maximum(ar, 1e-30) / np.maximum(am * comps[i].gain ** 2, 1e-30))
        im = ax.imshow(m, aspect="auto", cmap="RdBu_r", vmin=-2, vmax=2,
                       extent=[0.25, nh / 2 + 0.25, n - 0.5, -0.5])
        ax.set_yticks(range(n))
        ax.set_yticklabels(labels, fontsize=6)
        ax.set_xlabel("order (per revolution)", fontsize=7)
        ax.set_title(f"ln(recording / {tag} model) of envelope harmonics", fontsize=8)
    fig.colorbar(im, ax=axs, shrink=0.8)
    p = out / "figures" / "harmonic_residual.png"
    _savefig(fig, p)
    plt.close(fig)
    figs.append(("Residual by harmonic and operating point", p.name))
    # residual per operating point
    from .pipeline import residual_summary
    fig, ax = plt.subplots(figsize=(max(4, 0.9 * n + 2), 3))
    x = np.arange(n)
    b = [residual_summary([c]) for c in base]
    a = [residual_summary([c]) for c in after]
    ax.bar(x - 0.2, b, 0.4, label="original")
    ax.bar(x + 0.2, a, 0.4, label="updated")
    ax.set_xticks(x)
    ax.set_xticklabels([l + ("\n(fit)" if i in extras["fit_ops"] else "\n(held out)")
                        for i, l in enumerate(labels)], fontsize=6)
    ax.axhline(1.0, color="k", lw=0.5)
    ax.set_ylabel("mean z^2")
    ax.legend(fontsize=7)
    fig.tight_layout()
    p = out / "figures" / "residual_per_op.png"
    _savefig(fig, p)
    plt.close(fig)
    figs.append(("Residual per operating point (1 = noise floor)", p.name))
    # profiles of the fitted one-parameter physics: every simulated point, with the CI95
    for f in extras.get("found", []):
        prof = f.get("evidence", {}).get("profile")
        if not prof:
            continue
        pname, pv = next(iter(f["parameters"].items()))
        fig, ax = plt.subplots(figsize=(5.5, 3.2))
        order = np.argsort(prof["values"])
        ax.plot(np.asarray(prof["values"])[order], np.asarray(prof["chi2"])[order], "o-")
        ax.axvspan(pv["ci95"][0], pv["ci95"][1], color="C2", alpha=0.2, label="CI95")
        ax.axvline(pv["value"], color="C2", label=f"fitted ({prof.get('estimate', 'lowest point')})")
        ax.set_xlabel(f"{pname} ({pv['unit']})")
        ax.set_ylabel("chi2 (fit operating points)")
        ax.legend()
        fig.tight_layout()
        p = out / "figures" / f"profile_{f['physics']}.png"
        _savefig(fig, p)
        plt.close(fig)
        figs.append((f"Profile of {f['physics']} (each point a simulation)", p.name))
    return figs


def _html(report: dict, figs) -> str:
    e = html.escape
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>pistonslap explain</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}"
             "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px;font-size:13px}"
             "</style></head><body>",
             f"<h1>pistonslap explain</h1><p><b>Verdict: {e(report['verdict'])}</b></p>"]
    notes = list(report.get("notes") or []) + [
        f"{lab}: {n}" for lab, ns in zip(report.get("alignment", {}).get("operating_points", []),
                                         report.get("alignment", {}).get("notes", []))
        for n in ns]
    if notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{e(n)}</li>" for n in notes) + "</ul>")
    parts.append("<h2>Found</h2>")
    if report["found"]:
        parts.append("<table><tr><th>physics</th><th>parameter</th><th>value</th><th>CI95</th><th>evidence</th></tr>")
        for f in report["found"]:
            for pn, pv in f["parameters"].items():
                parts.append(f"<tr><td>{e(f['physics'])}</td><td>{e(pn)}</td><td>{pv['value']:.4g} {e(pv['unit'])}</td>"
                             f"<td>[{pv['ci95'][0]:.4g}, {pv['ci95'][1]:.4g}]</td>"
                             f"<td>{e(json.dumps(f['evidence'], default=str))}</td></tr>")
        parts.append("</table>")
    else:
        parts.append("<p>nothing found</p>")
    for key, title in (("unexplained", "Unexplained"), ("mismatch", "Located mismatch (model as given)")):
        parts.append(f"<h2>{title}</h2>")
        if report[key]:
            parts.append("<table><tr><th>crank_deg</th><th>band_hz</th><th>significance</th></tr>")
            for r in report[key]:
                parts.append(f"<tr><td>{r['crank_deg']}</td><td>{r['band_hz']}</td>"
                             f"<td>{e(json.dumps(r.get('significance', {})))}</td></tr>")
            parts.append("</table>")
        else:
            parts.append("<p>none</p>")
    if report.get("pressure"):
        sig = ", ".join(report.get("pressure_mismatch") or []) or "none"
        parts.append(f"<h2>Cylinder 1 pressure</h2><p>significant (model as given): {e(sig)}</p>"
                     "<table><tr><th>operating point</th><th></th><th>peak (MPa)</th>"
                     "<th>peak at (deg after TDC)</th><th>cycle std of ln peak</th><th>z (peak, angle)</th></tr>")
        for pr in report["pressure"]:
            rows = (("recording", pr["before"], 0, None), ("model as given", pr["before"], 1, pr["z_before"]),
                    ("updated model", pr["after"], 1, pr["z_after"]))
            for i, (tag, src, j, zs) in enumerate(rows):
                z = "" if zs is None else ", ".join(f"{v:.2f}" for v in zs)
                parts.append(f"<tr><td>{e(pr['operating_point']) if i == 0 else ''}</td><td>{tag}</td>"
                             f"<td>{src['peak_Pa'][j] / 1e6:.3f}</td><td>{src['peak_deg'][j]:.2f}</td>"
                             f"<td>{src['cov'][j]:.3f}</td><td>{z}</td></tr>")
        parts.append("</table>")
    res = report["residual"]
    parts.append("<h2>Residual</h2><table><tr><th></th><th>before</th><th>after</th></tr>"
                 f"<tr><td>fit operating points</td><td>{res['before']:.4g}</td><td>{res['after']:.4g}</td></tr>"
                 f"<tr><td>held out</td><td>{res['held_out_before']}</td><td>{res['held_out_after']}</td></tr></table>"
                 f"<p>{e(res['measure'])}</p>")
    parts.append(f"<p>Updated engine: {e(str(report['updated_engine']))}</p>")
    for cap, name in figs:
        parts.append(f"<h3>{e(cap)}</h3><img src='figures/{e(name)}' style='max-width:100%'>")
    sel = report.get("selection", {})
    parts.extend(_decisions_html(sel.get("history") or []))
    stats = {k: sel.get(k) for k in ("calibration", "chi2_inflation_phi", "bic_before", "bic_after")}
    parts.append("<h2>Statistics</h2><p>Yardstick per cell: recording's cycle-mean SE + the "
                 "model's own cycle-to-cycle spread + model floor; Bonferroni/Stouffer for the "
                 "maps; likelihood-ratio test (Bonferroni over candidates) for naming. The "
                 "empirical null is reported (scale 1 = not applied).</p><pre>"
                 + e(json.dumps(stats, indent=1, default=str)) + "</pre>")
    parts.append("<h2>Timing (s)</h2><pre>" + e(json.dumps(report["timing_s"], indent=1)) + "</pre>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _decisions_html(history: list) -> list:
    """The naming step's decisions, one row each: what was tried, added, rejected or pruned
    and the numbers it was judged by (effective chi2 units)."""
    rows = [h for h in history if h.get("step") in ("add", "reject", "refit-under", "prune-try", "prune")]
    if not rows:
        return []
    e = html.escape

    def num(v):
        return "" if v is None else f"{v:.1f}" if isinstance(v, (int, float)) else e(str(v))
    out = ["<h2>Decisions</h2><p>Each candidate that reached the test: its likelihood-ratio drop "
           "against the threshold, the share of the located excess it explains (and, where the "
           "model so far leaves a significant cylinder-pressure mismatch, the share of that), and "
           "(one fit point) the drop again on the next simulated cycles; a model term refitted "
           "under a tacho edge added after it, chi2 before and after the refit.</p><table><tr><th>step</th>"
           "<th>candidate</th><th>LR drop</th><th>threshold</th><th>explains</th>"
           "<th>next cycles</th><th>threshold</th></tr>"]
    for h in rows:
        if h["step"] == "refit-under":
            what = (f"chi2 {h['chi2_before']:.1f} -> {h['chi2']:.1f}, "
                    + ("kept" if h.get("kept") else "not kept"))
            out.append(f"<tr><td>refit</td><td>{e(h['candidate'])} under {e(h['under'])}</td>"
                       f"<td></td><td></td><td>{e(what)}</td><td></td><td></td></tr>")
            continue
        ex, exp = h.get("explained"), h.get("explained_pressure")
        exs = "" if ex is None else f"{ex:.0%}" + ("" if exp is None else f" (pressure {exp:.0%})")
        out.append(f"<tr><td>{e(h['step'])}</td><td>{e(str(h.get('candidate', '')))}</td>"
                   f"<td>{num(h.get('lr_drop'))}</td><td>{num(h.get('lr_threshold'))}</td>"
                   f"<td>{e(exs)}</td>"
                   f"<td>{num(h.get('replication_drop'))}</td><td>{num(h.get('replication_threshold'))}</td></tr>")
    out.append("</table>")
    return out


def _candidate(name: str):
    from ..config import ConfigError
    from .library import library_by_name
    try:
        return library_by_name([name])[0]
    except ConfigError:   # a name this library no longer holds: say 'accel', as before
        return None


def write_report(report: dict, out_dir, extras) -> Path:
    """Write the engine file(s), figures, ``report.json`` and ``report.html``; returns ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    found = ", ".join(f["physics"] for f in report["found"]) or "nothing"
    eng_path = extras["updated_engine"].save(out / "updated_engine.yaml",
                                             header=f"written by pistonslap explain; physics added: {found}")
    report["updated_engine"] = str(eng_path)
    filt = [f for f in report["found"] if f["evidence"].get("kind") == "filter"]
    if filt:
        import yaml
        on = sorted({getattr(_candidate(f["physics"]), "channel", "accel") for f in filt})
        text = ("# post-simulation physics found by pistonslap explain (applied to the simulated "
                + " and ".join(f"'{c}'" for c in on) + ")\n") + \
            yaml.safe_dump({f["physics"]: {k: v["value"] for k, v in f["parameters"].items()} for f in filt},
                           sort_keys=False)
        _atomic_write(out / "post_filters.yaml", text)
        report["post_filters"] = str(out / "post_filters.yaml")
    try:
        figs = _figures(out, extras)
    except Exception as exc:  # figures must not lose the numbers
        figs = []
        report.setdefault("notes", []).append(f"figures failed: {exc!r}")
    _atomic_write(out / "report.json", json.dumps(jsonable(report), indent=1, default=_default,
                                                  allow_nan=False))
    _atomic_write(out / "report.html", _html(report, figs))
    return out


def jsonable(x):
    """``x`` with numpy scalars as Python numbers and non-finite floats as None (strict JSON:
    a browser's ``JSON.parse`` and most parsers refuse NaN and Infinity)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)

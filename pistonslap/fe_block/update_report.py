"""Correlation report of a block update: JSON + PNG figures + one HTML page.

Holds: paired-modes tables before and after (test #, f_test, FE #, f_FE,
delta f %, MAC, test damping), unpaired modes on both sides, mean/max
|delta f| and min MAC, MAC matrices with values, before/after FRF overlays
at chosen response/reference pairs, the parameter history.
"""
from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from .frf_set import FRFSet
from .modal_id import ModalEstimate
from .updating import Correlation, UpdateResult, modal_accelerance


from ..atomic import atomic_write_bytes as _atomic_bytes

def _save_fig(fig, path: Path) -> None:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _atomic_bytes(path, buf.getvalue())


def correlation_dict(cor: Correlation, test: ModalEstimate, fe_freq) -> dict:
    return dict(band_hz=list(cor.band_hz), pairs=cor.pairs, **cor.summary(),
                unpaired_test=[dict(test=i, f_test=float(test.freq_hz[i]), zeta_test=float(test.damping[i]))
                               for i in cor.unpaired_test],
                unpaired_fe=[dict(fe=j, f_fe=float(fe_freq[j])) for j in cor.unpaired_fe])


def plot_mac(cor: Correlation, test: ModalEstimate, fe_freq, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lo, hi = cor.band_hz
    ti = np.where((test.freq_hz >= lo) & (test.freq_hz <= hi))[0]
    fj = np.where((fe_freq >= 0.9 * lo) & (fe_freq <= 1.1 * hi))[0]
    M = cor.mac[np.ix_(ti, fj)]
    fig, ax = plt.subplots(figsize=(0.45 * len(fj) + 2.5, 0.4 * len(ti) + 2.0))
    im = ax.imshow(M, vmin=0, vmax=1, cmap="viridis", aspect="auto")
    for a in range(M.shape[0]):
        for b in range(M.shape[1]):
            ax.text(b, a, f"{M[a, b]:.2f}", ha="center", va="center", fontsize=6,
                    color="black" if M[a, b] > 0.6 else "white")
    ax.set_xticks(range(len(fj)), [f"{j}\n{fe_freq[j]:.0f}" for j in fj], fontsize=6)
    ax.set_yticks(range(len(ti)), [f"{i}: {test.freq_hz[i]:.0f}" for i in ti], fontsize=7)
    ax.set_xlabel("FE mode (#, Hz)")
    ax.set_ylabel("test mode (#: Hz)")
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label="MAC")
    return fig


def plot_overlay(frf: FRFSet, res: UpdateResult, pairs_io, zeta_fe: float):
    """|accelerance| measured vs FE before/after for ``pairs_io`` [(o, i), ...]."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = frf.freq_hz
    fig, axes = plt.subplots(len(pairs_io), 1, figsize=(9, 2.6 * len(pairs_io)), squeeze=False)
    curves = {}
    for tag, fe, cor in (("before", res.fe_before, res.before), ("after", res.fe_after, res.after)):
        z = np.full(len(fe.freq_hz), zeta_fe)
        for p in cor.pairs:  # paired modes carry the measured damping
            z[p["fe"]] = p["zeta_test"]
        curves[tag] = modal_accelerance(f, fe.freq_hz, z, fe.out, fe.inp)
    for ax, (o, i) in zip(axes[:, 0], pairs_io):
        ax.semilogy(f, np.abs(frf.H[:, o, i]), "k", lw=0.8, label="measured")
        ax.semilogy(f, np.abs(curves["before"][:, o, i]), "C1", lw=0.8, alpha=0.8, label="FE before")
        ax.semilogy(f, np.abs(curves["after"][:, o, i]), "C0", lw=0.8, label="FE after")
        for b in res.after.band_hz:
            ax.axvline(b, color="0.6", ls=":", lw=0.8)
        ax.set_title(f"{frf.response_names[o]} / {frf.reference_names[i]}", fontsize=8)
        ax.set_ylabel("|A| (m/s^2/N)")
        ax.set_xlim(f[0], f[-1])
    axes[-1, 0].set_xlabel("frequency (Hz)")
    axes[0, 0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return fig


def _table(head, rows) -> str:
    h = "".join(f"<th>{html.escape(str(c))}</th>" for c in head)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{body}</table>"


def _pairs_rows(d):
    return [(p["test"], f"{p['f_test']:.1f}", p["fe"], f"{p['f_fe']:.1f}", f"{p['df_pct']:+.2f}",
             f"{p['mac']:.3f}", f"{100 * p['zeta_test']:.2f}") for p in d["pairs"]]


def identifiability_html(screen: dict, ident: dict) -> list:
    """HTML parts: per-parameter leverage (start and solution), 1-sigma and rating,
    singular values and condition of the fitted set."""
    if not ident:
        return []
    names = ident["parameters"]
    lev0 = dict(zip(screen.get("parameters", []), screen.get("leverage_pct_per_pct", [])))
    std = ident.get("std_pct") or [None] * len(names)
    rating = ident.get("rating") or [None] * len(names)
    rows = []
    for k, n in enumerate(names):
        rows.append((n, "yes" if ident["fitted"][k] else "no",
                     f"{lev0[n]:.3f}" if n in lev0 else "-", f"{ident['leverage_pct_per_pct'][k]:.3f}",
                     f"{ident['max_sensitivity_pct_per_pct'][k]:.3f}",
                     "-" if std[k] is None else f"{std[k]:.2f}", rating[k] or "-"))
    sv = ", ".join(f"{v:.3g}" for v in ident["singular_values"])
    return ["<h2>Identifiability</h2>",
            "<p>Leverage: RMS over the paired modes of the % frequency change per 1 % change of the "
            "parameter (max: the most sensitive mode). Update a parameter only where its leverage, "
            "times the accuracy wanted, clearly exceeds the frequency scatter the model cannot explain "
            "(<code>--parameters auto</code> picks them by leverage). 1 sigma = residual RMS "
            f"({ident.get('residual_rms_pct', float('nan')):.3f} %) through (J^T J)^-1 of the fitted set.</p>",
            _table(("parameter", "updated", "leverage at start", "leverage at solution", "max |S|",
                    "1 sigma (%)", "rating"), rows),
            f"<p>Singular values of the fitted sensitivity matrix J (relative frequency per relative "
            f"parameter, {ident['n_pairs']} pairs): {sv}; condition {ident['condition']:.3g}. "
            "A singular value near zero means a parameter combination the measured modes do not "
            "determine.</p>"]


def write_update_report(out: Path, *, frf: FRFSet, test: ModalEstimate, res: UpdateResult,
                        block_name: str, updated_yaml: Path, zeta_fe: float, extra: dict) -> dict:
    """Write ``report.json``, ``mac_before.png``, ``mac_after.png``, ``frf_overlay.png``,
    ``report.html`` into ``out``; returns the JSON content."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    before = correlation_dict(res.before, test, res.fe_before.freq_hz)
    after = correlation_dict(res.after, test, res.fe_after.freq_hz)
    data = dict(block=block_name, parameters=list(res.parameters),
                p_start=res.p_start.tolist(), p_final=res.p_final.tolist(),
                change_pct=(100 * (res.p_final / res.p_start - 1)).tolist(),
                test_modes=[dict(i=i, f_hz=float(f), zeta=float(z)) for i, (f, z) in
                            enumerate(zip(test.freq_hz, test.damping))],
                before=before, after=after, history=res.history, seconds=res.seconds,
                screening=res.screening, identifiability=res.identifiability,
                updated_yaml=str(updated_yaml), frf=dict(n_out=frf.n_out, n_in=frf.n_in,
                                                         f_max_hz=float(frf.freq_hz[-1]),
                                                         description=frf.description), **extra)
    _atomic_bytes(out / "report.json", json.dumps(data, indent=1).encode())
    import matplotlib.pyplot as plt

    for tag, cor, fe in (("before", res.before, res.fe_before), ("after", res.after, res.fe_after)):
        fig = plot_mac(cor, test, fe.freq_hz, f"MAC {tag} updating")
        _save_fig(fig, out / f"mac_{tag}.png")
        plt.close(fig)
    io_pairs = [(frf.n_out - frf.n_in + i, i) for i in range(frf.n_in) if frf.n_out >= frf.n_in]
    io_pairs = (io_pairs + [(0, 0)])[:3]
    fig = plot_overlay(frf, res, io_pairs, zeta_fe)
    _save_fig(fig, out / "frf_overlay.png")
    plt.close(fig)
    par_rows = [(n, f"{1e3 * a:.3f}", f"{1e3 * b:.3f}", f"{c:+.2f}")
                for n, a, b, c in zip(res.parameters, res.p_start, res.p_final, data["change_pct"])]
    parts = [f"<h1>Block update: {html.escape(block_name)}</h1>",
             f"<p>FRFs: {frf.n_out} responses x {frf.n_in} references to {frf.freq_hz[-1]:.0f} Hz "
             f"({html.escape(frf.description)}); {len(test)} test modes identified; "
             f"fit {res.seconds:.0f} s, {len(res.history) - 1} iterations.</p>",
             "<h2>Parameters</h2>", _table(("parameter", "start (mm)", "updated (mm)", "change %"), par_rows),
             f"<p>Updated block YAML: <code>{html.escape(str(updated_yaml))}</code></p>"]
    parts += identifiability_html(res.screening, res.identifiability)
    for tag, d in (("after", after), ("before", before)):
        parts += [f"<h2>Paired modes {tag} updating ({d['band_hz'][0]:.0f}-{d['band_hz'][1]:.0f} Hz)</h2>",
                  f"<p>mean |delta f| {d['mean_abs_df_pct']:.2f} %, max |delta f| {d['max_abs_df_pct']:.2f} %, "
                  f"min MAC {d['min_mac']:.3f}; {d['n_pairs']} pairs</p>",
                  _table(("test #", "f_test (Hz)", "FE #", "f_FE (Hz)", "delta f %", "MAC", "zeta_test %"),
                         _pairs_rows(d)),
                  "<p>Unpaired test modes: " + (", ".join(f"#{u['test']} {u['f_test']:.0f} Hz"
                                                        for u in d["unpaired_test"]) or "none") + "</p>",
                  "<p>Unpaired FE modes in band: " + (", ".join(f"#{u['fe']} {u['f_fe']:.0f} Hz"
                                                            for u in d["unpaired_fe"]) or "none") + "</p>",
                  f'<img src="mac_{tag}.png" alt="MAC {tag}">']
    parts += ["<h2>FRF overlay</h2>", '<img src="frf_overlay.png" alt="FRF overlay">']
    page = ("<!doctype html><html><head><meta charset='utf-8'><title>block update</title><style>"
            "body{font-family:sans-serif;max-width:1100px}table{border-collapse:collapse}"
            "td,th{border:1px solid #aaa;padding:2px 6px;font-size:13px}img{max-width:100%}"
            "</style></head><body>" + "\n".join(parts) + "</body></html>")
    _atomic_bytes(out / "report.html", page.encode())
    return data

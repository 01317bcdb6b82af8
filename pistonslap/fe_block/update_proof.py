"""The issue's updating proof on synthetic "measured" FRFs (used by the slow test and the benchmark).

A block with hidden thicknesses gives FRFs on a test wireframe (to 6400 Hz,
2 Hz lines) with random modal damping and noise, written to a UFF-58 file;
``update-block``'s code path (:func:`.update_cli.run_update`) then starts
from the block YAML's thicknesses and never sees the hidden ones.

``truth_mesh="shared"`` (default): the measured block is the updating
model's mesh (generated at the YAML's start geometry) morphed to the hidden
thicknesses, so model and truth differ only in thicknesses, damping, noise
and what identification makes of them. ``"own"``: the measured block is
meshed at its own thicknesses; the coarse updating mesh then differs from
it by its re-mesh scatter (measured 0.4 % mean, up to 1.9 % at maxh 50 mm),
which the thicknesses (0.04-0.08 % frequency per 1 %) cannot absorb.

Measured (``python benchmarks/bench_fe_block_update.py --proof-only``,
shared mesh, 94 x 4 FRFs, 2 % noise): side wall 6.550 -> 6.551 mm (+0.01 %),
deck 11.000 -> 10.989 mm (-0.10 %), 22 of 22 test modes in 400-4000 Hz
paired, min MAC 0.907, mean |df| 0.005 %, max 0.02 %; 267 s wall.
Own mesh (``--own-mesh``), maxh 0.05: +2.43 % / -0.76 %, 3 test modes
unpaired, min MAC 0.63. Own mesh on the near-converged size (``--own-mesh
--maxh 0.025 --grading 0.4``, 105k DOFs, 1750 s): side wall +0.60 %, deck
+6.2 % (rated "weak": 0.07 % frequency per 1 %), 16 of 23 test modes paired,
min MAC 0.62, mean |df| 0.11 %, max 0.45 % -- the frequencies fit, but the
deck is barely identifiable from 400-4000 Hz and close modes pair badly
across meshes.
"""
from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

from ..config import ConfigError
from .config import load_block_config
from .frf_set import write_frf_set
from .updating import simulate_measured_frf

#: hidden thicknesses of the proof (m); the 3sfe YAML starts at 6 mm side wall and 12 mm deck
HIDDEN = {"side_wall_thickness": 0.00655, "deck_thickness": 0.0110}


def run_proof(out_dir, *, block="3sfe", hidden=None, n_cylinders=4, maxh=0.05, grading=0.8,
              noise=0.02, seed=1, n_modes_truth=70, truth_mesh="shared", layout="grid",
              parameters=None, log=print) -> dict:
    """Returns the update report's JSON plus ``hidden``, ``errors_pct`` and ``criteria``."""
    from ..engine_model.engine import load_engine
    from .update_cli import run_update

    hidden = dict(HIDDEN if hidden is None else hidden)
    out_dir = Path(out_dir)
    cfg = load_block_config(block)
    eng = load_engine(None)
    if truth_mesh not in ("shared", "own"):
        raise ConfigError("truth_mesh", truth_mesh, "'shared' or 'own'")
    mesh = replace(cfg.mesh, maxh=maxh, maxh_bore=maxh, grading=grading)
    truth = replace(cfg, geometry=replace(cfg.geometry, **hidden), mesh=mesh)
    t0 = time.perf_counter()
    frf = simulate_measured_frf(truth, eng.bore, eng.cylinder_spacing, n_cylinders, n_modes=n_modes_truth,
                                noise=noise, seed=seed, layout=layout,
                                mesh_from=replace(cfg, mesh=mesh) if truth_mesh == "shared" else None)
    path = write_frf_set(out_dir / "measured.uff", frf)
    t_sim = time.perf_counter() - t0
    log(f"measured FRFs simulated ({frf.n_out}x{frf.n_in}, {t_sim:.0f} s) -> {path}")
    data = run_update(block, [path], out_dir / "report", parameters=parameters or ",".join(hidden), maxh=maxh,
                      grading=grading, n_cylinders=n_cylinders, log=log)
    g = cfg.geometry  # a parameter not updated stays at the start value
    fitted = dict(zip(data["parameters"], data["p_final"]))
    err = {n: 100 * (fitted.get(n, getattr(g, n)) / v - 1) for n, v in hidden.items()}
    a = data["after"]
    crit = {"thickness within 2 %": all(abs(e) <= 2.0 for e in err.values()),
            "every test mode in band paired": a["n_unpaired_test"] == 0,
            "min MAC >= 0.9": a["min_mac"] >= 0.9,
            "mean |df| <= 2 %": a["mean_abs_df_pct"] <= 2.0,
            "max |df| <= 5 %": a["max_abs_df_pct"] <= 5.0}
    data.update(hidden=hidden, errors_pct=err, criteria=crit, simulate_s=t_sim, truth_mesh=truth_mesh,
                layout=layout)
    return data

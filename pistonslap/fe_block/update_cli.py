"""``pistonslap update-block``: update a block's thicknesses against measured FRFs."""
from __future__ import annotations

import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from ..config import ConfigError


def register(subparsers):
    p = subparsers.add_parser(
        "update-block", help="fit block thicknesses to measured FRFs (UFF-58 or HDF5) and write a report")
    p.add_argument("frf_files", metavar="FRF_FILE", nargs="+",
                   help="accelerance FRFs: .uff/.unv (UFF-58 with dataset 15 points) or pistonslap .h5; "
                        "several files = several references on the same responses")
    p.add_argument("--block", required=True, help="block YAML path or name in pistonslap/data/blocks")
    p.add_argument("--out", required=True, help="output directory (report.html/json, PNGs, updated YAML)")
    p.add_argument("--engine", default=None, help="engine YAML path or name (bore layout; default the package's)")
    p.add_argument("--parameters", default="side_wall_thickness,deck_thickness",
                   help="comma-separated geometry fields to update, or 'auto' (chosen among the morphable "
                        "thicknesses by their leverage on the paired modes; default %(default)s)")
    p.add_argument("--min-leverage", type=float, default=0.02,
                   help="with --parameters auto: smallest RMS %% frequency change per 1 %% change of the "
                        "least visible parameter combination (default %(default)s)")
    p.add_argument("--band", nargs=2, type=float, default=(400.0, 4000.0), metavar=("F1", "F2"),
                   help="frequency band of the matched modes, Hz (default 400 4000)")
    p.add_argument("--maxh", type=float, default=0.05,
                   help="global mesh size of the updating model, m (bores meshed at the same size; default 0.05)")
    p.add_argument("--grading", type=float, default=0.8, help="netgen grading of the updating mesh")
    p.add_argument("--cylinders", type=int, default=None,
                   help="number of cylinders of the block (default the engine's; fewer = a quick slice)")
    p.add_argument("--max-iter", type=int, default=12, help="Levenberg-Marquardt iterations (default 12)")
    p.add_argument("--modal-method", choices=("plscf", "lscf"), default="plscf",
                   help="mode identification: poly-reference LSCF (default) or sdypy-EMA's LSCF")
    p.set_defaults(func=_run)


def _dump_yaml_atomic(path: Path, mapping: dict, header: str) -> None:
    import yaml

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp.yaml")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(header)
            yaml.safe_dump(mapping, fh, sort_keys=False)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def run_update(block, frf_files, out, *, engine=None, parameters=("side_wall_thickness", "deck_thickness"),
               band_hz=(400.0, 4000.0), maxh=0.05, grading=0.8, max_iter=12, n_cylinders=None,
               min_leverage=0.02, modal_method="plscf", log=print) -> dict:
    """The whole command as a function; returns the report's JSON content."""
    from ..config import to_mapping
    from ..engine_model.engine import load_engine
    from .config import load_block_config
    from .frf_set import merge_references, read_frf_set
    from .modal_id import identify_modes
    from .morph import MorphableBlock
    from .update_report import write_update_report
    from .updating import onto_walls, update_block

    if not (0 < band_hz[0] < band_hz[1]):
        raise ConfigError("band", list(band_hz), "0 < F1 < F2")
    from .morph import MORPH_PARAMETERS

    params = tuple(s.strip() for s in (parameters.split(",") if isinstance(parameters, str) else parameters))
    select = "all"
    if params == ("auto",):
        params, select = MORPH_PARAMETERS, "auto"
    for name in params:  # fail before the slow steps
        if name not in MORPH_PARAMETERS:
            raise ConfigError("parameters", name, "one of " + ", ".join(MORPH_PARAMETERS))
    cfg = load_block_config(block)
    eng = load_engine(engine)
    frf = merge_references([read_frf_set(f) for f in frf_files])
    if frf.freq_hz[-1] < band_hz[1]:
        raise ConfigError("band", list(band_hz), f"inside the FRFs' range (to {frf.freq_hz[-1]:.0f} Hz)")
    t0 = time.perf_counter()
    test = identify_modes(frf, band_hz[0], band_hz[1], method=modal_method)
    t1 = time.perf_counter()
    log(f"identified {len(test)} modes in {band_hz[0]:.0f}-{band_hz[1]:.0f} Hz ({modal_method}, {t1 - t0:.1f} s)")
    mesh = replace(cfg.mesh, maxh=maxh, maxh_bore=maxh, grading=grading)
    ucfg = replace(cfg, mesh=mesh)
    import numpy as np

    pts = onto_walls(ucfg, eng.bore, np.vstack([frf.response_points, frf.reference_points]))
    n_cyl = eng.n_cylinders if n_cylinders is None else int(n_cylinders)
    if n_cyl < 1:
        raise ConfigError("cylinders", n_cyl, ">= 1")
    mb = MorphableBlock(ucfg, eng.bore, eng.cylinder_spacing, n_cyl, parameters=params,
                        sensor_points=pts)
    log(f"updating model: {len(mb.free_dofs)} DOFs, built in {mb.build_seconds:.1f} s")
    if select == "auto":
        log("parameters chosen by leverage on the paired modes (see the report's identifiability table)")
    res = update_block(mb, test, frf, band_hz=tuple(band_hz), max_iter=max_iter, select=select,
                       min_leverage=min_leverage,
                       verbose=lambda h: log(f"  iter {h['iter']}: p = {np.round(np.array(h['p']) * 1e3, 3)} mm, "
                                             f"{h['n_pairs']} pairs, mean |df| {h['mean_abs_df_pct']:.2f} %"))
    new_cfg = res.updated_config(cfg)
    out = Path(out)
    yaml_path = out / f"{cfg.name}_updated.yaml"
    header = (f"# {cfg.name} updated by `pistonslap update-block` against {len(frf_files)} FRF file(s):\n"
              + "".join(f"#   {n}: {a * 1e3:.3f} -> {b * 1e3:.3f} mm\n"
                        for n, a, b in zip(res.parameters, res.p_start, res.p_final)))
    _dump_yaml_atomic(yaml_path, to_mapping(new_cfg), header)
    data = write_update_report(out, frf=frf, test=test, res=res, block_name=cfg.name,
                               updated_yaml=yaml_path, zeta_fe=cfg.damping.zeta,
                               extra=dict(identify_s=t1 - t0, n_dof=len(mb.free_dofs),
                                          frf_files=[str(f) for f in frf_files]))
    idf = res.identifiability
    for k, n in enumerate(idf.get("parameters", [])):
        if idf["fitted"][k] and idf.get("std_pct"):
            log(f"  {n}: {1e3 * res.p_final[list(res.parameters).index(n)]:.3f} mm +- {idf['std_pct'][k]:.2f} % "
                f"(1 sigma, {idf['rating'][k]}), leverage {idf['leverage_pct_per_pct'][k]:.3f} % per %")
    a = data["after"]
    log(f"after: {a['n_pairs']} pairs, mean |df| {a['mean_abs_df_pct']:.2f} %, max {a['max_abs_df_pct']:.2f} %, "
        f"min MAC {a['min_mac']:.3f}; report {out / 'report.html'}")
    return data


def _run(args) -> int:
    run_update(args.block, args.frf_files, args.out, engine=args.engine, parameters=args.parameters,
               band_hz=tuple(args.band), maxh=args.maxh, grading=args.grading, max_iter=args.max_iter,
               n_cylinders=args.cylinders, min_leverage=args.min_leverage, modal_method=args.modal_method)
    return 0

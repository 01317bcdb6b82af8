"""Command-line commands of the combustion-pressure model.

``pistonslap pressure``      table of the model at operating points (and optional CSV of the traces)
``pistonslap pressure-fit``  update the pressure model against a measured, cycle-averaged trace

Registered by ``register(subparsers)`` (called from the engine model's CLI).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..config import ConfigError
from .engine import load_engine
from .pressure import balance_check, brake_torque, imep, pressures

SEED_SPEEDS = (1500.0, 2000.0, 3000.0)
SEED_LOADS = (50.0, 80.0, 110.0)


def _engine(args):
    eng = load_engine(args.engine)
    overrides = {}
    for item in args.set or ():
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ConfigError("--set", item, "NAME=VALUE, e.g. combustion.ignition_offset_deg=5")
        overrides[name.strip()] = value.strip()
    return eng.with_overrides(overrides) if overrides else eng


from ..atomic import atomic_write_text as _atomic_write_text

def _common(p):
    p.add_argument("--engine", default=None, help="engine YAML file or bundled name (default: toyota_3sfe)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override an engine field, e.g. combustion.cov_peak_pressure=0.03 (repeatable)")


def _cmd_pressure(args) -> int:
    eng = _engine(args)
    speeds = args.speed or list(SEED_SPEEDS)
    loads = args.load or list(SEED_LOADS)
    misfire = tuple(args.misfire or ())
    if args.out and (len(speeds) != 1 or len(loads) != 1):
        raise ConfigError("--out", str(args.out), "one --speed and one --load (a CSV holds one operating point)")
    print(f"engine {eng.name}; misfire {list(misfire) or 'none'}; "
          f"cov_peak_pressure {eng.combustion.cov_peak_pressure:g}; cycles {args.cycles}, seed {args.seed}")
    print("   rpm    N m  spark_BTDC  p_man_bar  peak_bar  peak_ATDC  IMEPn_bar  torque_Nm  balance_%")
    last = None
    for n in speeds:
        for t in loads:
            tr = pressures(eng, n, t, n_cycles=args.cycles, seed=args.seed, misfire=misfire)
            pk, ang = tr.peak()
            bal = balance_check(tr)
            print(f"{n:6.0f} {t:6.1f} {tr.ignition_deg_btdc:11.1f} {tr.intake_pressure_Pa / 1e5:10.3f} "
                  f"{pk.max() / 1e5:9.2f} {ang[int(np.argmax(pk))]:10.1f} {imep(tr).mean() / 1e5:10.3f} "
                  f"{brake_torque(tr).mean():10.2f} {bal['max_abs_difference_pct']:10.2f}")
            last = tr
    if args.out:
        out = Path(args.out)
        cols = [last.crank_deg] + [last.cylinder(c, cycle=k) for k in range(last.n_cycles)
                                   for c in range(1, last.n_cylinders + 1)]
        head = "crank_deg," + ",".join(f"p{c}_cycle{k}_Pa" for k in range(last.n_cycles)
                                       for c in range(1, last.n_cylinders + 1))
        rows = np.column_stack(cols)
        lines = [head] + [",".join(f"{v:.6g}" for v in r) for r in rows]
        _atomic_write_text(out, "\n".join(lines) + "\n")
        print(f"wrote {out}")
    return 0


def _read_trace_csv(path: str):
    """Two columns: crank angle (deg, 0 = firing TDC of cylinder 1) and pressure (Pa); '#' comments / a header allowed."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError("--trace", path, "an existing CSV file")
    rows = []
    with open(p, encoding="utf-8") as fh:
        for i, line in enumerate(fh, 1):
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            parts = [s for s in line.replace(";", ",").replace("\t", ",").split(",") if s.strip()]
            try:
                vals = [float(s) for s in parts[:2]]
            except ValueError:
                if not rows:          # a header line
                    continue
                raise ConfigError(f"--trace {path} line {i}", line, "two numbers: crank_deg, pressure_Pa") from None
            if len(vals) != 2:
                raise ConfigError(f"--trace {path} line {i}", line, "two numbers: crank_deg, pressure_Pa")
            rows.append(vals)
    if not rows:
        raise ConfigError("--trace", path, "a CSV with rows crank_deg, pressure_Pa")
    a = np.array(rows)
    return a[:, 0], a[:, 1]


def _cmd_pressure_fit(args) -> int:
    from .pressure_fit import DEFAULT_FIT_PARAMS, fit_pressure_model
    eng = _engine(args)
    th, p = _read_trace_csv(args.trace)
    params = tuple(s.strip() for s in args.params.split(",")) if args.params else DEFAULT_FIT_PARAMS
    fitted, rep = fit_pressure_model(eng, th, p, args.speed, args.load, cylinder=args.cylinder, params=params)
    print(f"fit at {args.speed:g} rpm, {args.load:g} N m, cylinder {args.cylinder}: "
          f"{'converged' if rep['success'] else 'NOT converged'} ({rep['nfev']} evaluations)")
    for k, v in rep["params_after"].items():
        flag = "  (at bound)" if k in rep["at_bound"] else ""
        print(f"  {k:24s} {rep['params_before'][k]:11.5g} -> {v:11.5g}{flag}")
    for tag in ("before", "after"):
        r = rep[tag]
        print(f"  {tag:6s}: peak error {r['peak_error_pct']:+.2f} %, peak angle error "
              f"{r['peak_angle_error_deg']:+.2f} deg, rms {r['rms_pct']:.2f} % of peak")
    print("predicted at the seed operating points (peak bar, deg ATDC):")
    for n in SEED_SPEEDS:
        cells = []
        for t in SEED_LOADS:
            pk, ang = pressures(fitted, n, t).peak()
            cells.append(f"{n:.0f}/{t:.0f}: {pk[0] / 1e5:5.1f} @{ang[0]:4.1f}")
        print("  " + "  ".join(cells))
    if args.out:
        out = fitted.save(args.out, header=f"pressure model fitted by 'pistonslap pressure-fit' to {args.trace} "
                                             f"at {args.speed:g} rpm, {args.load:g} N m, cylinder {args.cylinder}")
        print(f"wrote {out}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("pressure", help="combustion-pressure model at operating points")
    _common(p)
    p.add_argument("--speed", type=float, action="append", metavar="RPM",
                   help="speed, rpm (repeatable; default the seed's 1500, 2000, 3000)")
    p.add_argument("--load", type=float, action="append", metavar="NM",
                   help="brake torque, N m (repeatable; default the seed's 50, 80, 110)")
    p.add_argument("--misfire", type=int, action="append", metavar="CYL", help="misfiring cylinder (repeatable)")
    p.add_argument("--cycles", type=int, default=1, help="engine cycles (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the cycle-to-cycle variation")
    p.add_argument("--out", default=None, help="CSV of the traces (one operating point)")
    p.set_defaults(func=_cmd_pressure)

    q = subparsers.add_parser("pressure-fit", help="fit the pressure model to a measured cycle-averaged trace")
    _common(q)
    q.add_argument("--trace", required=True, help="CSV: crank_deg (0 = firing TDC of cyl 1), pressure_Pa")
    q.add_argument("--speed", type=float, required=True, metavar="RPM")
    q.add_argument("--load", type=float, required=True, metavar="NM")
    q.add_argument("--cylinder", type=int, default=1)
    q.add_argument("--params", default=None,
                   help="comma-separated combustion fields to fit (default: ignition_deg_btdc, "
                        "burn_duration_deg, wiebe_m, polytropic_compression, polytropic_expansion, "
                        "heat_release_fraction, fmep_Pa)")
    q.add_argument("--out", default=None, help="write the fitted engine YAML here")
    q.set_defaults(func=_cmd_pressure_fit)

"""Commands: ``sweep``, ``cases expand|list|show``, ``import csv|wav|mat``, ``rig``."""
from __future__ import annotations

import json
import signal
import sys
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("sweep", help="run a study YAML into a resumable case store",
                              description="Run every case of a study that is not yet in the store. "
                              "Safe to interrupt (Ctrl-C, SIGTERM, even SIGKILL) and re-run: finished "
                              "cases are kept and skipped. Exit code 1 when some case failed.")
    p.add_argument("study", help="study YAML path or bundled name (e.g. paper)")
    p.add_argument("--store", help="store folder (default: ./<study name>.cases)")
    _backend_args(p)
    p.add_argument("--retry-failed", action="store_true", help="run again cases that failed before")
    p.add_argument("--limit", type=int, help="run at most this many of the study's cases (first ones)")
    p.add_argument("--block", help="block YAML path/name replacing the study's block (flexible block)")
    p.add_argument("--rigid", action="store_true", help="rigid bore instead of the study's block "
                   "(quick; no accelerometer channel)")
    p.set_defaults(func=_sweep)

    c = subparsers.add_parser("cases", help="expand a study, or list/show the cases in a store")
    csub = c.add_subparsers(dest="cases_command", metavar="ACTION", required=True)
    e = csub.add_parser("expand", help="list the cases a study expands into (nothing is run)")
    e.add_argument("study")
    e.add_argument("--ids", action="store_true", help="print one line per case")
    e.set_defaults(func=_expand)
    ls = csub.add_parser("list", help="cases in a store, filtered by parameters")
    ls.add_argument("--store", required=True)
    ls.add_argument("--where", nargs="*", default=[], metavar="NAME=VALUE",
                    help="e.g. speed_rpm=2000 fault_state=healthy slap_cylinders=1")
    ls.add_argument("--status", choices=("done", "failed"))
    ls.add_argument("--json", action="store_true", help="one JSON object per line")
    ls.set_defaults(func=_list)
    sh = csub.add_parser("show", help="one case: parameters, outcome and channels")
    sh.add_argument("case_id", help="case id or a unique prefix")
    sh.add_argument("--store", required=True)
    sh.set_defaults(func=_show)

    im = subparsers.add_parser("import", help="import a CSV, WAV or MATLAB .mat file into a recording (HDF5)",
                               description="Channel mapping, units and fs from a YAML sidecar "
                               "(<data>.yaml beside the file, or --sidecar) and/or options. "
                               "Nothing is written unless the whole file is valid.")
    im.add_argument("format", choices=("csv", "wav", "mat"))
    im.add_argument("file")
    im.add_argument("--out", required=True, help="output recording (.h5)")
    im.add_argument("--sidecar", help="YAML with speed_rpm, load_Nm, fs, channels, ...")
    im.add_argument("--fs", type=float, help="sample rate, Hz")
    im.add_argument("--speed-rpm", type=float, dest="speed_rpm")
    im.add_argument("--load-Nm", type=float, dest="load_Nm")
    im.add_argument("--engine")
    im.add_argument("--time-column", dest="time_column")
    im.add_argument("--description")
    im.add_argument("--channel", action="append", default=[], metavar="NAME=COLUMN[,unit=U,...]",
                    help="e.g. accel=ch0,scale=9.80665  tacho=ch1  pressure_1=p1,scale=1e5 "
                    "(.mat: the variable, struct.field, or NAME:K for column K of a matrix)")
    im.set_defaults(func=_import)

    r = subparsers.add_parser("rig", help="generate the virtual test rig's recordings (synthetic stand-ins "
                              "for the seed's measured test cases)")
    r.add_argument("--config", default="default", help="rig YAML path or bundled name")
    r.add_argument("--out", default="rig_recordings", help="output store folder")
    r.add_argument("--cycles", type=int, help="override the rig's cycles per recording")
    r.add_argument("--limit", type=int, help="generate only the first N test cases")
    r.add_argument("--block", help="block YAML path/name the rig's block is derived from (its "
                   "block_overrides change the walls); replaces the rig file's block")
    r.add_argument("--rigid", action="store_true", help="rigid bore instead of the rig's flexible block "
                   "(no accelerometer channel)")
    r.add_argument("--list", action="store_true", help="print the design's counts and stop")
    _backend_args(r)
    r.set_defaults(func=_rig)


def _out(line: str) -> None:
    """print to stdout; a closed pipe (``| head``) ends the output quietly."""
    try:
        print(line)
    except BrokenPipeError:
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(0)


def _backend_args(p) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on an existing Dask cluster")
    g.add_argument("--local-cluster", action="store_true", help="run on a Dask LocalCluster")
    p.add_argument("--workers", type=int, help="worker processes (default: all cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _terminate_as_interrupt() -> None:
    # SIGTERM -> KeyboardInterrupt: the runner stops its workers; finished cases stay
    def handler(signum, frame):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, handler)


def _run(cases, store_dir, args, label) -> int:
    from .runner import run_cases
    from .store import CaseStore
    _terminate_as_interrupt()
    backend = "dask" if args.scheduler else "local-cluster" if args.local_cluster else "local"
    store = CaseStore(store_dir)
    s = run_cases(cases, store, backend=backend, workers=args.workers, scheduler=args.scheduler,
                  retry_failed=getattr(args, "retry_failed", False), progress=not args.no_progress,
                  label=label)
    print(f"{label}: {s.total} cases: {s.done} run, {s.failed} failed, {s.skipped_done} already done"
          + (f", {s.skipped_failed} failed before (--retry-failed to run)" if s.skipped_failed else "")
          + (f", {s.recovered} recovered" if s.recovered else "")
          + f"; {s.elapsed_s:.1f} s; store {store.root}", file=sys.stderr)
    for cid, why in s.failures.items():
        print(f"  failed {cid}: {why}", file=sys.stderr)
    return 1 if s.failed else 0


def _sweep(args) -> int:
    from .study import expand_study, load_study
    from dataclasses import replace
    study = load_study(args.study)
    if args.block:
        study = replace(study, block=args.block)
    if args.rigid:
        study = replace(study, block=None)
    cases = expand_study(study)
    if args.limit is not None:
        cases = cases[:max(args.limit, 0)]
    return _run(cases, args.store or f"{study.name}.cases", args, study.name)


def _expand(args) -> int:
    from .study import count_cases, expand_study, load_study
    study = load_study(args.study)
    cases = expand_study(study)
    n = count_cases(cases)
    print(f"study {study.name}: {n['total']} cases ({n['slap']} slap, {n['normal']} normal clearance "
          f"of which {n['misfire']} misfire); n_variations {study.n_variations} -> "
          f"{n['slap'] * study.n_variations} slap + {n['normal'] * study.n_variations} normal varied cases")
    if args.ids:
        for c in cases:
            s = c.summary()
            _out(f"{c.case_id}  {s['fault_state']:<24} {s['speed_rpm']:>6g} rpm {s['load_Nm']:>5g} N m  "
                  f"seed {s['seed']}")
    return 0


def _list(args) -> int:
    from .store import CaseStore, StoreError, parse_where
    if not Path(args.store).is_dir():
        raise StoreError(f"{args.store}: no such store folder")
    store = CaseStore(args.store)
    rows = store.query(parse_where(args.where), args.status)
    for e in rows:
        if args.json:
            _out(json.dumps(e, sort_keys=True))
            continue
        p = e["params"]
        extra = e.get("reason", "")[:80] if e["status"] == "failed" else e.get("file", "")
        _out(f"{e['case_id']}  {e['status']:<6} {p.get('fault_state', '-'):<24} "
              f"{p.get('speed_rpm', 0):>6g} rpm {p.get('load_Nm', 0):>5g} N m  {extra}")
    print(f"{len(rows)} cases", file=sys.stderr)
    return 0


def _show(args) -> int:
    from ..recording import Recording
    from .store import CaseStore, StoreError
    if not Path(args.store).is_dir():
        raise StoreError(f"{args.store}: no such store folder")
    store = CaseStore(args.store)
    e = store.get(args.case_id)
    print(json.dumps(e, indent=2, sort_keys=True))
    if e["status"] == "done":
        rec = Recording.read(store.root / e["file"])
        print(f"recording: source {rec.source}, {rec.speed_rpm:g} rpm, {rec.load_Nm:g} N m, engine {rec.engine}")
        for n, ch in rec.channels.items():
            print(f"  {n:<12} {ch.data.size:>8} samples  {ch.fs:g} Hz  {ch.unit:<6} {ch.quantity}"
                  f"  rms {float((ch.data ** 2).mean() ** 0.5):.4g}")
    return 0


def _import(args) -> int:
    from .importers import build_spec, import_file
    over = {k: getattr(args, k) for k in ("fs", "speed_rpm", "load_Nm", "engine", "time_column",
                                          "description")}
    if isinstance(over["time_column"], str) and over["time_column"].isdigit():
        over["time_column"] = int(over["time_column"])
    spec = build_spec(args.file, args.sidecar, over, args.channel)
    out = import_file(args.format, args.file, spec, args.out)
    print(f"wrote {out}", file=sys.stderr)
    return 0


def _rig(args) -> int:
    from dataclasses import replace
    from .rig import expand_rig, load_rig, rig_summary
    rig = load_rig(args.config)
    if args.cycles is not None:
        rig = replace(rig, simulation=replace(rig.simulation, cycles=args.cycles))
    if args.block:
        rig = replace(rig, block=args.block)
    use_block = not args.rigid
    if rig.block is None or args.rigid:
        print("rig: no flexible block (block: null or --rigid; give --block NAME): rigid bore, so no "
              "accelerometer channel and no block-wall differences", file=sys.stderr)
    cases = expand_rig(rig, block=use_block)
    if args.list:
        n = rig_summary(cases)
        print(f"rig {rig.name}: {n['total']} test cases: {n['slap']} slap ({n['slap_cyl1_seed_design']} in "
              f"cylinder 1 at 3x/6x = the seed's design), {n['normal']} normal clearance "
              f"({n['misfire']} with misfire)")
        return 0
    if args.limit is not None:
        cases = cases[:max(args.limit, 0)]
    return _run(cases, args.out, args, f"rig {rig.name}")

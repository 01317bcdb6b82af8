"""Commands ``pistonslap features`` and ``pistonslap kurtogram``.

``features FILE.h5 ...`` prints (and with ``--json`` saves) the two-cycle
harmonic amplitudes and phases of the squared envelope of each recording;
``kurtogram FILE.h5`` prints the fast kurtogram's pick and can save the plot.
Bad input raises a PistonslapError, which the top-level CLI prints as one
line with exit code 2.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..config import ConfigError

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "features", help="two-cycle harmonic amplitudes/phases of the squared envelope per recording",
        description="Band-pass, squared envelope, crank-angle resampling, synchronous average and "
                    "harmonics 1..N of the 720-deg cycle (seed section 3) for each recording.")
    p.add_argument("files", nargs="+", metavar="FILE.h5", help="pistonslap recordings")
    p.add_argument("--band", nargs=2, type=float, metavar=("LO", "HI"), default=(400.0, 3200.0),
                   help="band-pass edges in Hz (default 400 3200)")
    p.add_argument("--harmonics", type=int, default=40, help="number of harmonics (default 40)")
    p.add_argument("--samples-per-cycle", type=int, default=1440, help="crank samples per 720 deg (default 1440)")
    p.add_argument("--firing", default="auto", choices=("auto", "pressure", "cam", "vibration", "assumed"),
                   help="evidence for the firing TDC (default auto: pressure_1, else cam, else vibration)")
    p.add_argument("--channel", default="accel", help="vibration channel (default accel)")
    p.add_argument("--show", type=int, default=10, help="harmonics printed per file (default 10; all in --json)")
    p.add_argument("--json", metavar="OUT", help="save all features as JSON")
    p.set_defaults(func=_features)

    k = subparsers.add_parser("kurtogram", help="fast kurtogram (Antoni 2007) of a recording's vibration",
                              description="Fast kurtogram of one channel; prints the most impulsive band.")
    k.add_argument("file", metavar="FILE.h5")
    k.add_argument("--nlevel", type=int, default=None,
                   help="decomposition levels (default 7, or the deepest the recording's length "
                        "allows, log2(n) - 7, when that is less)")
    k.add_argument("--channel", default="accel", help="channel (default accel)")
    k.add_argument("--out", metavar="FIG.png", help="save the kurtogram plot")
    k.set_defaults(func=_kurtogram)


from ..atomic import atomic_write_text as _write_text_atomic

def _features(args) -> int:
    from ..recording import Recording
    from .features import envelope_features
    if args.show < 0:
        raise ConfigError("--show", args.show, ">= 0")
    out = {}
    for path in args.files:
        rec = Recording.read(path)
        f = envelope_features(rec, band_hz=tuple(args.band), samples_per_cycle=args.samples_per_cycle,
                              n_harmonics=args.harmonics, firing=args.firing, channel=args.channel)
        out[str(path)] = f.to_dict()
        print(f"{path}: {f.speed_rpm:.1f} rpm, {f.n_cycles} cycles, band {f.band_hz[0]:g}-{f.band_hz[1]:g} Hz, "
              f"firing TDC by {f.firing_method}")
        print(f"  {f.ambiguity}")
        for n in f.notes:
            print(f"  note: {n}")
        print("  harmonic   amplitude      cycle-std   phase_deg")
        sd = f.amplitude_std
        for h in range(min(args.show, f.n_harmonics)):
            print(f"  {h + 1:8d}  {f.amplitude[h]:10.4g}  {sd[h]:10.4g}  {f.phase_deg[h]:9.2f}")
    if args.json:
        _write_text_atomic(Path(args.json), json.dumps(out, indent=1))
        print(f"saved {args.json}")
    return 0


#: the kurtogram's depth unless --nlevel says otherwise or the recording is too short for it
DEFAULT_NLEVEL = 7


def _kurtogram(args) -> int:
    from ..recording import Recording
    from .kurtogram import fast_kurtogram
    rec = Recording.read(args.file, channels=[args.channel])
    ch = rec[args.channel]
    nlevel = args.nlevel
    if nlevel is None:
        deepest = int(np.floor(np.log2(max(ch.data.size, 1)))) - 7
        nlevel = min(DEFAULT_NLEVEL, max(deepest, 1))
        if nlevel < DEFAULT_NLEVEL:
            print(f"pistonslap kurtogram: note: {ch.data.size} samples allow {nlevel} level(s), not "
                  f"{DEFAULT_NLEVEL} (a level needs n >= 2**(level+7)): the narrowest bands are "
                  f"{ch.fs / 2 / 2 ** nlevel:.4g} Hz wide", file=sys.stderr)
    r = fast_kurtogram(ch.data, ch.fs, nlevel, envelope=False)
    print(f"{args.file} [{args.channel}]: Kmax {r.kmax:.4g} at level {r.level:.3g}, "
          f"fc {r.fc_hz:.6g} Hz, bandwidth {r.bandwidth_hz:.6g} Hz, band {r.band_hz[0]:.6g}-{r.band_hz[1]:.6g} Hz")
    if args.out:
        from .plots import plot_kurtogram, save_figure
        import matplotlib.pyplot as plt
        fig = plot_kurtogram(r)
        save_figure(fig, args.out)
        plt.close(fig)
        print(f"saved {args.out}")
    return 0

"""``pistonslap diagnose``: run a saved three-stage model on recordings."""
from __future__ import annotations

import json
import sys

import numpy as np

from ..config import PistonslapError
from ..signal.tacho import firing_guessed
from .crank_maps import UNCERTAIN_LEAD


def _speed_note(pipe, speed_rpm, cylinder):
    """How severity was rated at an untrained speed (blend or edge model), else None."""
    row = pipe.rater_.speed_weights(speed_rpm, cylinder)[0]
    if len(row) == 2:
        (lo, _), w_lo = row[0]
        (hi, _), w_hi = row[1]
        return (f"severity rated at {speed_rpm:g} rpm, an untrained speed, as {w_lo:.2f} x the "
                f"{lo:g} rpm model + {w_hi:.2f} x the {hi:g} rpm model")
    (used, _), _ = row[0]
    if abs(used - speed_rpm) > 0.1 * used:
        return (f"severity rated with the {used:g} rpm model, the nearest trained speed to "
                f"{speed_rpm:g} rpm (no extrapolation beyond the trained speeds)")
    return None


def range_note(pipe, speed_rpm, load_Nm):
    """A note when the model's normal engine at the operating point is interpolated, else None.

    MLP1 reads a recording against the normal engine at its operating point.
    At a point with calibration recordings (the reference-gain table) that is
    the calibration itself; elsewhere it is interpolated between tabulated
    points (:mod:`.points`) - the gains between the calibrated points, the
    model's baseline between the trained points when there is no table -
    and single harmonics can be a few tenths of a decade off (the model's own
    normal engine at 1750/95, 2000/65, 2500/65 and 2500/80 rpm/N m read 0.05,
    0.30, 0.17 and 0.24 decades rms off its interpolated baseline over MLP1's
    harmonics, where a far-cylinder 3x slap adds about 0.1). Outside the
    trained range the edge point is used.
    """
    if not hasattr(pipe, "baseline_points_"):
        return None
    from .points import is_point, outside_range
    from .reference import check_reference_gains

    def listed(pts):
        return ", ".join(f"{s:g}/{q:g}" for s, q in pts) + " rpm/N m"

    bp = np.asarray(pipe.baseline_points_, dtype=float)
    gp = None if pipe.reference_gains is None else check_reference_gains(pipe.reference_gains)[0]
    calibrated = gp is not None and is_point(gp, speed_rpm, load_Nm)
    parts = []
    out = outside_range(bp, speed_rpm, load_Nm)
    if out:
        have = (f"{bp[:, 0].min():g}-{bp[:, 0].max():g} rpm, "
                f"{bp[:, 1].min():g}-{bp[:, 1].max():g} N m")
        parts.append(f"it is outside the trained range ({have}) in {' and '.join(out)}, so MLP1 "
                     "and the PNN extrapolate")
    if gp is not None and not calibrated:
        parts.append(f"no calibration recording was made there (calibrated: {listed(gp)}), so the "
                     "engine's normal envelope there is interpolated")
    elif gp is None and not is_point(bp, speed_rpm, load_Nm):
        parts.append(f"the model was not trained there (trained: {listed(bp)}), so its normal "
                     "engine there is interpolated")
    if not parts:
        return None
    note = f"operating point {speed_rpm:g} rpm, {load_Nm:g} N m: " + "; ".join(parts)
    if not calibrated:
        note += (". Interpolated, single harmonics can be a few tenths of a decade off, so a p_slap "
                 "not clearly 0 or 1 is uncertain here; normal recordings of the engine at this "
                 "point (--calibration) make MLP1 read against them")
    return note


#: decades beyond the training rows' level span before a recording is called unlike them
LEVEL_MARGIN_DECADES = 0.5


def level_note(pipe, amplitudes, speed_rpm, load_Nm):
    """A note when a recording's overall level lies outside what the model trained on, else None.

    The level is :meth:`DiagnosisPipeline.level_excess` (median log10 excess of
    the harmonics over the normal engine); the model's training rows span
    ``level_range_``. Beyond it by more than :data:`LEVEL_MARGIN_DECADES` the
    networks extrapolate: the usual causes are a unit mislabelled (g read as
    m/s^2 is -1.98: the squared envelope scales with 9.81**2), another sensor
    position or mounting, or another engine.
    """
    if not hasattr(pipe, "level_range_"):
        return None
    lv = float(pipe.level_excess(amplitudes, speed_rpm, load_Nm)[0])
    lo, hi = pipe.level_range_
    if lo - LEVEL_MARGIN_DECADES <= lv <= hi + LEVEL_MARGIN_DECADES:
        return None
    side = "quieter" if lv < lo else "louder"
    return (f"vibration level {10 ** lv:.3g} x the model's normal engine (median over harmonics), "
            f"{side} than anything it was trained on ({10 ** lo:.3g}-{10 ** hi:.3g} x): the "
            "diagnosis is an extrapolation; check the channel's unit, the sensor's position and "
            "mounting, and the calibration (--calibration)")


def diagnose_file(pipe, path, second_opinion: bool = False, tacho_offset_deg: float = 0.0):
    """Diagnose one recording file with a loaded :class:`DiagnosisPipeline`.

    Features are made with the model's stored ``signal_settings`` so they
    match training. Only :meth:`Recording.read` is used, which never loads
    ``/truth``.

    Parameters
    ----------
    pipe : DiagnosisPipeline
    path : str
    second_opinion : bool
        Add :func:`map_opinion`'s notes (the crank-window maps' disagreements).
    tacho_offset_deg : float
        Crank angle (deg) at which the recording's tacho edge comes (negative: before
        TDC; ``explain``'s ``tacho_offset``), passed to :func:`envelope_features`. It
        moves harmonic ``n``'s phase by ``n x offset / 2``, so only the located cylinder
        can change (amplitudes are shift-invariant); the crank maps that choose a guessed
        stroke read 10-deg windows and do not take it.

    Returns
    -------
    result : dict
        ``{"recording", "slap", "p_slap", "cylinder", "severity", "clearance_ratio"}``.
    notes : list of str
        Warnings from the signal chain and the severity-model choice.
    """
    from ..recording import Recording
    from ..signal import envelope_features
    from .diagnosis import ModelError

    rec = Recording.read(path)
    settings = dict(pipe.signal_settings or {})
    if tacho_offset_deg:
        settings["tacho_offset_deg"] = float(tacho_offset_deg)
    feats = envelope_features(rec, **settings)
    stroke, pre = None, []
    if firing_guessed(feats.firing_method) and getattr(pipe, "crank_maps_", None) is not None:
        try:
            stroke = pipe.crank_maps_.choose(rec)
        except PistonslapError as e:   # e.g. a stated speed off the tacho's: the guess stands
            pre.append(f"the firing TDC stays the vibration's guess: the recording's crank-window "
                       f"maps could not be made ({e})")
        if stroke is not None and stroke.other:
            feats = envelope_features(rec, **settings, other_stroke=True)
    try:
        d = pipe.diagnose(feats.amplitude, feats.phase_deg, rec.speed_rpm, rec.load_Nm)[0]
    except ValueError as e:  # e.g. features unlike training
        raise ModelError(f"{path}: cannot diagnose with this model: {e}") from None
    notes = list(feats.notes) + model_notes(pipe, feats.amplitude, rec.speed_rpm, rec.load_Nm, d)
    notes += pre + [n for n in [firing_note(feats.firing_method, feats.ambiguity, d["cylinder"], stroke)]
                    if n]
    if second_opinion:
        notes += map_opinion(pipe, rec, d, stroke)[1]
    return {"recording": str(path), **d}, notes


def map_opinion(pipe, rec, diagnosis, stroke=None):
    """The crank-window maps' second opinion on a diagnosis: (:class:`.crank_maps.MapMatch` or
    None, list of notes where it disagrees with MLP1 or the PNN).

    The recording's map starts at the TDC its features do (``stroke`` when one
    was chosen). None and no notes for a model without labelled maps. The maps
    are a nearest-neighbour reading of the training simulations' own block and
    sensor: on the rig (the training's mesh, walls 11-13 % off) they found 40/40
    slap cases with 0/21 false alarms; on the explain benchmark's 200
    normal-clearance recordings (a block modelled otherwise: first-order mesh,
    6 kHz reduction) they read 86 as slap, where MLP1 read 8.
    """
    ref = getattr(pipe, "crank_maps_", None)
    if ref is None or ref.cylinder is None:
        return None, []
    from .crank_maps import crank_band_map
    try:
        cmap = stroke.crank_map if stroke is not None and stroke.crank_map is not None else \
            crank_band_map(rec, other_stroke=bool(stroke is not None and stroke.other))
    except PistonslapError:      # e.g. a stated speed off the tacho's: no second opinion
        return None, []
    m = ref.match(cmap, rec.speed_rpm, rec.load_Nm)
    where = f"the training recordings' crank-window maps at {m.point[0]:g} rpm / {m.point[1]:g} N m"
    notes = []
    if diagnosis["slap"] and m.cylinder == 0:
        notes.append(f"slap found by MLP1 (p {diagnosis['p_slap']:.2f}), but the nearest of {where} is a "
                     f"normal one (distance {m.distance_normal:.4g}, the nearest slap map "
                     f"{m.distance_slap:.4g}): second opinion, not the answer")
    elif not diagnosis["slap"] and m.cylinder > 0:
        notes.append(f"no slap found by MLP1 (p {diagnosis['p_slap']:.2f}), but the nearest of {where} "
                     f"holds cylinder {m.cylinder}'s slap (distance {m.distance_slap:.4g}, the nearest "
                     f"normal map {m.distance_normal:.4g}): second opinion, not the answer")
    cyl = diagnosis["cylinder"]
    if cyl is not None and m.cylinder > 0 and m.slap_cylinder != int(cyl):
        notes.append(f"cylinder {cyl} located by the PNN, but {where} point to cylinder "
                     f"{m.slap_cylinder} (its nearest slap map at distance {m.distance_slap:.4g}, "
                     f"another cylinder's at {m.distance_other_cylinder:.4g}): second opinion, not "
                     "the answer")
    return m, notes


#: a cylinder's 360-deg twin in an inline four (either firing order, 1-3-4-2 or 1-2-4-3)
TWIN_CYLINDER = {1: 4, 4: 1, 2: 3, 3: 2}


def firing_note(method, ambiguity, cylinder, stroke=None):
    """A note on a located cylinder whose firing stroke was not read from pressure or cam.

    A once-per-revolution tacho marks both of cylinder 1's TDCs; which is the
    firing one is read from ``pressure_1`` or a ``cam`` channel when the file
    has one, else guessed from the vibration (:func:`pistonslap.signal.tacho.firing_pulses`).
    A wrong guess shifts the cycle by 360 deg: detection (amplitudes) is
    unchanged, the located cylinder becomes its twin. On the virtual rig's 88
    recordings the vibration's guess disagreed with pressure in 11: 8 at
    3000 rpm (where cylinder 1's own slap can ring louder after its exchange
    TDC), 2 with cylinder 4 slapping, 1 with cylinder 1 misfiring. A model
    with the training recordings' maps (``stroke``, a
    :class:`.crank_maps.StrokeChoice`) has chosen the start by them instead (84
    of those 88 right, 3 of the 4 misses uncertain); the note then says so,
    and names the twin only when that choice is uncertain. None for pressure
    or cam, or when nothing was located.
    """
    if not firing_guessed(method) or cylinder is None:
        return None
    twin = TWIN_CYLINDER.get(int(cylinder))
    alt = f", possibly cylinder {twin} instead" if twin else ""
    if stroke is not None:
        how = ("one revolution after the vibration's guess" if stroke.other else
               "the vibration's guess")
        told = (f"the firing TDC told by the training recordings' crank-window maps at "
                f"{stroke.point[0]:g} rpm / {stroke.point[1]:g} N m ({how}; distance "
                f"{stroke.distance:.4g} against {stroke.distance_other:.4g} one revolution off)")
        if not stroke.uncertain:
            return f"cylinder {cylinder} located without a pressure_1 or cam channel, {told}"
        return (f"cylinder {cylinder} located without a pressure_1 or cam channel{alt}: {told} is "
                f"UNCERTAIN (lead {100 * stroke.lead:.1f} %, under {100 * UNCERTAIN_LEAD:g} %). "
                "A pressure_1 or cam channel in the recording settles it")
    return (f"cylinder {cylinder} located without a pressure_1 or cam channel{alt}: {ambiguity}. "
            "A pressure_1 or cam channel in the recording settles it")


def model_notes(pipe, amplitudes, speed_rpm, load_Nm, diagnosis):
    """What to tell the user about one diagnosis beside its answer: a list of str.

    The operating point against the trained and calibrated ones (:func:`range_note`), the
    level against the training rows (:func:`level_note`) and, for a detected
    slap, how its severity was rated at an untrained speed.
    """
    notes = [range_note(pipe, speed_rpm, load_Nm), level_note(pipe, amplitudes, speed_rpm, load_Nm)]
    if diagnosis["slap"] and not load_Nm > 0:
        notes.append(f"severity not rated at load_Nm = {load_Nm:g}: MLP2 reads the amplitudes per "
                     "N m of load, so it rates loaded running only")
    elif diagnosis["slap"]:
        notes.append(_speed_note(pipe, speed_rpm, diagnosis["cylinder"]))
    return [n for n in notes if n]


def rereference(pipe, paths):
    """Re-reference ``pipe`` to normal-clearance recordings of the engine to diagnose.

    Sets ``reference_gains`` (per harmonic and operating point) when the model
    was saved with such a table, else ``reference_gain``.

    Parameters
    ----------
    pipe : DiagnosisPipeline
    paths : list of str
        Recordings of that engine (and measuring chain) at normal clearance, at
        the operating points to be diagnosed (best) or the model's trained ones;
        at a point the model was not trained at they are compared with its
        normal engine interpolated there. Never the recordings diagnosed.

    Returns
    -------
    gain : float
        The pooled level gain (also set when the per-harmonic table is).
    per_point : list of dict

    Raises
    ------
    ModelError
        No recording has a level to compare (e.g. every one all zeros).
    """
    from ..recording import Recording
    from ..signal import envelope_features
    from .diagnosis import ModelError

    amps, speeds, loads = [], [], []
    for path in paths:
        rec = Recording.read(path)
        amps.append(envelope_features(rec, **(pipe.signal_settings or {})).amplitude)
        speeds.append(rec.speed_rpm)
        loads.append(rec.load_Nm)
    try:
        gain, per = pipe.reference_gain_from(np.vstack(amps), speeds, loads)
    except ValueError as e:
        raise ModelError(f"--calibration: {e}") from None
    if not per:
        raise ModelError("--calibration: no recording has an envelope level to compare; allowed: "
                         "normal-clearance recordings with vibration")
    table = None
    if pipe.reference_gains is not None:
        table, per = pipe.reference_gains_from(np.vstack(amps), speeds, loads)
    pipe.set_params(reference_gain=gain, reference_gains=table)
    return gain, per


def _diagnose(args) -> int:
    from .diagnosis import DiagnosisPipeline

    pipe = DiagnosisPipeline.load(args.model)
    if args.calibration:
        old = pipe.reference_gain
        gain, per = rereference(pipe, args.calibration)
        kind = "per-harmonic gains and " if pipe.reference_gains is not None else ""
        print(f"pistonslap diagnose: note: {kind}reference gain {gain:.4g} from {len(args.calibration)} "
              f"calibration recording(s) at {len(per)} operating point(s) (model's: {old:.4g})",
              file=sys.stderr)
    failed = 0
    for path in args.files:
        try:
            result, notes = diagnose_file(pipe, path, second_opinion=args.second_opinion,
                                          tacho_offset_deg=args.tacho_offset_deg)
        except PistonslapError as e:
            if len(args.files) == 1:
                raise
            print(f"pistonslap diagnose: {path}: error: {e}", file=sys.stderr)
            failed += 1
            continue
        for n in notes:
            print(f"pistonslap diagnose: {path}: note: {n}", file=sys.stderr)
        print(json.dumps(result), flush=True)
    return 2 if failed else 0


def register(subparsers):
    p = subparsers.add_parser(
        "diagnose", help="detect, locate and rate piston slap in recordings with a saved model",
        description="Print one JSON object per recording: {recording, slap, p_slap, cylinder, "
                    "severity, clearance_ratio}; cylinder/severity/clearance_ratio are null "
                    "when no slap is detected. Severity is on the seed's scale (0.5 = 3x, "
                    "1.0 = 6x normal clearance); clearance_ratio = 6 x severity. Never reads "
                    "/truth. A model from `pistonslap run` is referenced to the normal envelope of "
                    "the engine its calibration recordings came from (model.json "
                    "reference_gains, per harmonic and operating point); for another engine or "
                    "measuring chain, or operating points it was not calibrated at, pass "
                    "normal-clearance recordings of that engine at those points with "
                    "--calibration. Notes on stderr say where a recording's operating point or "
                    "level is unlike what the model was made for.")
    p.add_argument("--model", required=True, metavar="DIR",
                   help="model folder written by DiagnosisPipeline.save")
    p.add_argument("--calibration", action="append", metavar="NORMAL.h5", default=[],
                   help="a normal-clearance recording of the engine diagnosed, at an operating "
                        "point to be diagnosed or one the model was trained on (repeat the option "
                        "for several); sets the model's reference gains for this run (never pass "
                        "the files diagnosed)")
    p.add_argument("--second-opinion", action="store_true",
                   help="also note where the training recordings' crank-window maps (their nearest "
                        "one) disagree with MLP1 or the PNN; reliable only on recordings of the "
                        "training's block and sensor (on normal recordings of a block modelled otherwise they "
                        "read 43 %% as slap, where MLP1 read 4 %%)")
    p.add_argument("--tacho-offset-deg", type=float, default=0.0, metavar="DEG",
                   help="crank angle at which the recordings' tacho edge comes (deg, negative = "
                        "before cylinder-1 TDC; e.g. the tacho_offset `pistonslap explain` found); "
                        "default 0")
    p.add_argument("files", nargs="+", metavar="FILE.h5", help="recordings (pistonslap HDF5)")
    p.set_defaults(func=_diagnose)

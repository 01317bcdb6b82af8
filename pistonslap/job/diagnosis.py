"""The main job's diagnosis of the test recordings from their features (no ``/truth`` read)."""
from __future__ import annotations


def diagnose_rows(pipe, rows) -> list[dict]:
    """Diagnose test recordings from their features (no ``/truth`` involved).

    Each result: the ``pistonslap diagnose`` fields plus the ungated stage
    outputs (``stage_cylinder``, ``stage_severity``, ``stage_clearance_ratio``)
    for the report's case-by-case figures, and ``notes``: what ``diagnose``
    would say on stderr about the model against the recording (its operating
    point and level: :func:`pistonslap.classifiers.cli.model_notes`; where the
    crank-window maps disagree: :func:`~pistonslap.classifiers.cli.map_opinion`), and
    the maps' own answer (``map_cylinder``: 0 normal, else the slapping cylinder;
    ``map_slap_cylinder``: the nearest slap map's cylinder), None without maps.
    """
    from ..classifiers.cli import map_opinion, model_notes
    from ..recording import Recording
    maps = getattr(pipe, "crank_maps_", None) is not None
    out = []
    for r in rows:
        a, p = r["amplitude"][None, :], r["phase_deg"][None, :]
        s, q = float(r["speed_rpm"]), float(r["load_Nm"])
        d = pipe.diagnose(a, p, s, q)[0]
        st = pipe.stages(a, p, s, q)
        m, map_notes = map_opinion(pipe, Recording.read(r["file"]), d) if maps else (None, [])
        out.append({"recording": r["file"], "case_id": r["case_id"], "speed_rpm": s, "load_Nm": q, **d,
                    "stage_cylinder": int(st["cylinder"][0]), "stage_severity": float(st["severity"][0]),
                    "stage_clearance_ratio": float(st["clearance_ratio"][0]),
                    # the crank-window maps' second opinion: 0 = normal, else the slapping cylinder
                    "map_cylinder": None if m is None else m.cylinder,
                    "map_slap_cylinder": None if m is None else m.slap_cylinder,
                    "notes": model_notes(pipe, a, s, q, d) + map_notes})
    return out

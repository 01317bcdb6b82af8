"""pistonslap.report: the main job's report folder (HTML page, PNG figures, results.json).

:func:`write_report` scores the rig diagnosis against ``/truth``
(:mod:`.scoring`, the only reader of truth in the job), draws the
counterparts of the seed's Figures 7, 8, 10, 12, 20, 23 and 24
(:mod:`.figures`) and writes ``index.html`` (:mod:`.html`) with relative
links to the PNGs.
"""
from .build import write_report
from .scoring import SEED_RESULTS, score, truth_of

__all__ = ["write_report", "score", "truth_of", "SEED_RESULTS"]

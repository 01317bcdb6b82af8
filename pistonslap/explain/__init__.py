"""pistonslap.explain: find what the simulation left out.

Steps (each in its own module, each visible in the report):

1. align (:mod:`.features`): filter-bank squared envelopes on crank angle,
   per cycle, for recording and simulation alike;
2. locate (:mod:`.locate`): crank-window x band residual maps, significance
   against the recording's cycle-to-cycle scatter (Bonferroni / Stouffer);
3. name (:mod:`.library` candidates, :mod:`.selector` optimiser): screen by
   sensitivity signatures, bounded least squares with warm and multiple
   starts, forward selection by BIC with backward pruning, CI95;
4. model it: the updated engine YAML (:mod:`.report`);
5. show the fit improve: residual before/after on fit and held-out
   operating points, overlays (:mod:`.report`).

Entry point: :func:`explain` (CLI ``pistonslap explain``).
"""
from .features import Aligned, FeatureSpec, align
from .library import Candidate, FilterCandidate, ModelCandidate, Parameter, default_library, library_by_name
from .locate import CompareSettings, compare_all, find_regions
from .pipeline import ExplainSettings, explain
from .selector import Selector, SelectorSettings
from .simulator import SimSettings, Simulator

__all__ = ["Aligned", "FeatureSpec", "align", "Candidate", "FilterCandidate", "ModelCandidate",
           "Parameter", "default_library", "library_by_name", "CompareSettings", "compare_all",
           "find_regions", "ExplainSettings", "explain", "Selector", "SelectorSettings",
           "SimSettings", "Simulator"]

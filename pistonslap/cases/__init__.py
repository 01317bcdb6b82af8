"""Case sweeps: studies, a resumable case store, runners, importers and the virtual test rig.

- :mod:`.study`: study YAML -> :class:`Case` list with content-derived ids
  (:func:`load_study`, :func:`expand_study`; bundled ``paper`` study).
- :mod:`.store`: one recording per case + an append-only JSONL index
  (:class:`CaseStore`), safe to kill at any moment.
- :mod:`.runner`: local process pool, an existing Dask cluster, or a Dask
  LocalCluster (:func:`run_cases`, :func:`run_study`).
- :mod:`.importers`: CSV / WAV into the recording format.
- :mod:`.rig`: the virtual test rig (synthetic stand-in for measurements).
"""
from .study import Case, Study, FaultState, case_id, count_cases, expand_study, load_study, study_from_mapping
from .store import CaseStore, StoreError
from .runner import RunSummary, run_case, run_cases, run_study
from .rig import MeasurementChain, RigConfig, apply_measurement_chain, expand_rig, load_rig

__all__ = ["Case", "Study", "FaultState", "case_id", "count_cases", "expand_study", "load_study",
           "study_from_mapping", "CaseStore", "StoreError", "RunSummary", "run_case", "run_cases",
           "run_study", "MeasurementChain", "RigConfig", "apply_measurement_chain", "expand_rig",
           "load_rig"]

"""The main job's stages (``pistonslap run``), in the order a case flows through them.

- :mod:`.config` - :class:`RunConfig`, the job's validated settings;
- :mod:`.designs` - which cases are simulated (training study, rig test and
  calibration recordings) and running them into case stores;
- :mod:`.features` - envelope features per recording (cached) and the
  training rows they make;
- :mod:`.training` - feature selection, hidden sizes and the three-stage fit
  on simulation only;
- :mod:`.diagnosis` - the fitted pipeline applied to the test recordings;
- :mod:`.common` - JSON output, messages and the job's error.

:mod:`pistonslap.pipeline` runs them (resumable, keyed by their inputs) and
writes the report.
"""

"""pistonslap: piston-slap simulation on Exudyn, vibration features, diagnosis.

Subpackages, in the order a case flows through them:

- :mod:`pistonslap.engine_model` -- engine YAML, combustion pressure, the
  Exudyn crank train with piston secondary motion, film and Hertz contact.
- :mod:`pistonslap.fe_block` -- the flexible block: mesh, FE, Craig-Bampton
  reduction, coupling into Exudyn, model updating against FRFs.
- :mod:`pistonslap.recording` -- the one HDF5 format for simulated and
  measured recordings.
- :mod:`pistonslap.signal` -- tacho, angular resampling, kurtogram, squared
  envelope, two-cycle harmonics, feature selection.
- :mod:`pistonslap.cases` -- studies, sweeps, the store, importers, the rig.
- :mod:`pistonslap.classifiers` -- detection MLP, localization PNN, severity MLPs.
- :mod:`pistonslap.explain` -- locate, name and model what a simulation left out.
"""
__version__ = "0.1.0"

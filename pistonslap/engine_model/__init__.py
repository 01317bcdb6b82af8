"""The engine model: engine definition, combustion pressure, and the Exudyn crank train.

Main entry points: :func:`simulate` (one operating point -> Recording),
:func:`side_thrust_eq1` (the seed's analytic side thrust), :class:`Engine`
and :func:`default_engine` (the YAML engine definition). Exudyn itself is
imported only when a model is built.
"""
from .engine import (Engine, Piston, ConRod, Crank, Clearance, Thermal, Film, Contact,
                     PinJoint, Combustion, default_engine, load_engine, engine_file)
from .kinematics import side_thrust_eq1
# Importing the submodule first, then binding the name, keeps
# ``pistonslap.engine_model.simulate`` the function (a later
# ``import pistonslap.engine_model.simulate`` finds the module in sys.modules
# and does not rebind the package attribute).
from . import simulate as _simulate_module  # noqa: F401
from .simulate import simulate

__all__ = ["Engine", "Piston", "ConRod", "Crank", "Clearance", "Thermal", "Film", "Contact", "PinJoint",
           "Combustion", "default_engine", "load_engine", "engine_file", "side_thrust_eq1", "simulate"]

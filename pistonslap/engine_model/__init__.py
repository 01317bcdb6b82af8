"""The engine model: engine definition, combustion pressure, and the Exudyn crank train.

Main entry points: :func:`simulate` (one operating point -> Recording),
:func:`side_thrust_eq1` (the seed's analytic side thrust), :class:`Engine`
and :func:`default_engine` (the YAML engine definition).
"""
from .engine import (Engine, Piston, ConRod, Crank, Clearance, Thermal, Film, Contact,
                     PinJoint, Combustion, default_engine, load_engine, engine_file)
from .kinematics import side_thrust_eq1


def simulate(engine, speed_rpm, load_Nm, **kwargs):
    """Simulate one operating point; see :func:`pistonslap.engine_model.simulate.simulate`."""
    from .simulate import simulate as _simulate   # imports exudyn only when used
    return _simulate(engine, speed_rpm, load_Nm, **kwargs)

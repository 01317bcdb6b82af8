"""The engine model: engine definition, combustion pressure, and the Exudyn crank train."""
from .engine import (Engine, Piston, ConRod, Crank, Clearance, Thermal, Film, Contact,
                     PinJoint, Combustion, default_engine, load_engine, engine_file)

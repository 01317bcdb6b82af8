"""pistonslap.fe_block -- the flexible engine block.

Parametric block geometry (netgen OCC) -> second-order tetra mesh -> FE mass
and stiffness (exudyn.FEM) -> Craig-Bampton model with the liners' contact
patches as interface nodes (plus correction vectors) -> cached on disk ->
one constant-matrix ``ObjectGenericODE2`` in the engine's Exudyn system.

Main entry points: :class:`FlexibleBlock`, :class:`RigidBlock` (same
contract, :mod:`.interface`), :func:`load_block_config`.
"""
from .interface import PATCH_POINTS, BlockHandles, RigidBlock, patch_reference_position  # noqa: F401


def __getattr__(name):  # heavy modules load on first use
    if name == "FlexibleBlock":
        from .block import FlexibleBlock
        return FlexibleBlock
    if name in ("BlockConfig", "load_block_config"):
        from . import config
        return getattr(config, name)
    raise AttributeError(name)

"""The flexible block in an Exudyn system (two-way coupled).

Formulation: the block is clamped at its feet, so its Craig-Bampton matrices
are constant. It enters Exudyn as one ``ObjectGenericODE2`` with constant
mass, stiffness and damping matrices over

* one ``NodePoint`` per contact patch (3 displacement coordinates = the
  patch translation, a physical interface coordinate), and
* one ``NodeGenericODE2`` holding the fixed-interface modal amplitudes.

Patch markers are ``MarkerNodePosition`` on the patch nodes: a connector
there applies its force straight into the block's equations and reads the
patch's displaced position back (two-way coupling). No floating frame, no
per-step matrix updates; the Jacobian is the constant K and D.

Measured cost (``python benchmarks/bench_fe_block_formulations.py``, 2000 rpm,
3sfe_sweep: 48 patch + 71 modal coordinates, one core, idle machine): 3.6 CPU s
per engine cycle on EigenDense against 0.5 for the rigid block; EXUdense 8.6,
EigenSparse 4.8, the same matrices stored sparse 6.2 (Exudyn's sparse
products cost ~6 ns per entry, its dense ones ~1.4 ns). The flexible wall also
raises the Jacobian updates about 5x (204 vs 44 per 1235 steps). A
modal-diagonal form (M = I, K, D diagonal) tied to the patches by
``ObjectConnectorCoordinateVector`` constraints is 13x slower per step (their
reaction forces grow with rows x modes^2); a fixed-frame
``ObjectFFRFreducedOrder`` without FFRF terms gave a non-finite Jacobian; the
one-way path fails its agreement test (squared envelope correlation 0.81 /
0.63 for rigid-bore / static-compliance forces, need 0.95). The 1.5 s target
is not met.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import ConfigError, check_positive
from .cache import cache_dir, cache_key, load_reduced, save_reduced
from .config import BlockConfig, load_block_config
from .fe import FullModel, build_full_model
from .interface import PATCH_POINTS, _check_heights
from .reduction import ReducedModel, craig_bampton


def _engine_layout(engine, bore, cylinder_spacing, n_cylinders):
    if engine is not None:
        bore = engine.bore if bore is None else bore
        cylinder_spacing = engine.cylinder_spacing if cylinder_spacing is None else cylinder_spacing
        n_cylinders = engine.n_cylinders if n_cylinders is None else n_cylinders
    if bore is None or cylinder_spacing is None:
        raise ConfigError("engine", None, "an Engine or bore and cylinder_spacing in m")
    check_positive("bore", bore)
    check_positive("cylinder_spacing", cylinder_spacing)
    n_cylinders = 4 if n_cylinders is None else int(n_cylinders)
    if n_cylinders < 1:
        raise ConfigError("n_cylinders", n_cylinders, ">= 1")
    if cylinder_spacing <= bore:
        raise ConfigError("cylinder_spacing", cylinder_spacing, f"> bore ({bore})")
    return float(bore), float(cylinder_spacing), n_cylinders


class FlexibleBlock:
    """Craig-Bampton block, built (or loaded from the cache) on first use.

    Parameters
    ----------
    config : BlockConfig
    engine : optional engine dataclass with ``bore``, ``cylinder_spacing``, ``n_cylinders``
    bore, cylinder_spacing, n_cylinders : override/replace the engine's values (m)
    patch_heights_m : (y_top, y_bottom) m, skirt top/bottom with the piston at TDC
    use_cache : read/write the disk cache (:func:`.cache.cache_dir`)
    """

    def __init__(self, config: BlockConfig, engine=None, *, bore=None, cylinder_spacing=None,
                 n_cylinders=None, patch_heights_m=(0.2, 0.16), use_cache: bool = True):
        if not isinstance(config, BlockConfig):
            raise ConfigError("config", type(config).__name__, "a BlockConfig")
        _check_heights(patch_heights_m)
        self.config = config
        self.bore, self.cylinder_spacing, self.n_cylinders = _engine_layout(
            engine, bore, cylinder_spacing, n_cylinders)
        self.patch_heights_m = (float(patch_heights_m[0]), float(patch_heights_m[1]))
        self.use_cache = use_cache
        self._reduced: ReducedModel | None = None
        self.last_load = {}  # how the last reduced model was obtained, with timings

    @classmethod
    def from_yaml(cls, path_or_name, engine=None, **kw) -> "FlexibleBlock":
        return cls(load_block_config(path_or_name), engine, **kw)

    @classmethod
    def for_engine(cls, config, engine, **kw) -> "FlexibleBlock":
        """Block for ``engine`` with patches at the engine model's skirt heights at TDC.

        ``config`` is a BlockConfig or a YAML path/name.
        """
        from ..engine_model.model import skirt_heights_at_tdc

        if not isinstance(config, BlockConfig):
            config = load_block_config(config)
        kw.setdefault("patch_heights_m", skirt_heights_at_tdc(engine))
        return cls(config, engine, **kw)

    @property
    def layout(self) -> dict:
        return dict(bore=self.bore, cylinder_spacing=self.cylinder_spacing,
                    n_cylinders=self.n_cylinders, patch_heights_m=self.patch_heights_m)

    @property
    def cache_path(self) -> Path:
        return cache_dir() / f"{self.config.name}-{cache_key(self.config, self.layout)}.npz"

    def full_model(self, *, with_patches: bool = True) -> FullModel:
        """The clamped full FE model (not cached; tens of seconds for a fine mesh)."""
        return build_full_model(self.config, self.bore, self.cylinder_spacing, self.n_cylinders,
                                self.patch_heights_m, with_patches=with_patches)

    def reduced(self) -> ReducedModel:
        """The Craig-Bampton model (memory, then disk cache, then built and cached)."""
        import time

        if self._reduced is not None:
            return self._reduced
        t0 = time.perf_counter()
        path = self.cache_path
        if self.use_cache and path.is_file():
            try:
                self._reduced = load_reduced(path)
                self.last_load = dict(source="cache", seconds=time.perf_counter() - t0, path=str(path))
                return self._reduced
            except (OSError, ValueError, KeyError):
                pass  # unreadable cache entry: rebuild and overwrite
        full = self.full_model()
        t1 = time.perf_counter()
        red = self.config.reduction
        rm = craig_bampton(full, red.cutoff_hz, red.max_modes, correction=red.correction_vectors)
        rm.info.update(mesh_s=full.mesh_seconds, assemble_s=full.assemble_seconds,
                       n_nodes=full.n_nodes, patch_nodes=full.patch_node_counts.tolist())
        t2 = time.perf_counter()
        if self.use_cache:
            save_reduced(path, rm)
        self._reduced = rm
        self.last_load = dict(source="built", seconds=time.perf_counter() - t0, fe_s=t1 - t0,
                              reduce_s=t2 - t1, path=str(path))
        return rm

    def damping_matrix(self) -> np.ndarray:
        d = self.config.damping
        return self.reduced().damping_matrix(d.model, d.zeta, d.band_hz)

    def add_to_mbs(self, mbs) -> "FlexibleBlockHandles":
        """Add the block as one ObjectGenericODE2; returns the handles."""
        import exudyn.itemInterface as eii

        rm = self.reduced()
        nb = rm.n_boundary
        m = len(rm.mode_hz)
        nodes, markers = [], {}
        for k, (key, ref) in enumerate(zip(rm.patch_keys, rm.patch_positions)):
            nd = mbs.AddNode(eii.NodePoint(referenceCoordinates=list(map(float, ref))))
            nodes.append(nd)
            mk = mbs.AddMarker(eii.MarkerNodePosition(nodeNumber=nd))
            markers[tuple(key)] = (mk, np.array(ref, float))
        modal = mbs.AddNode(eii.NodeGenericODE2(referenceCoordinates=[0.0] * m,
                                                initialCoordinates=[0.0] * m,
                                                initialCoordinates_t=[0.0] * m,
                                                numberOfODE2Coordinates=m))
        nodes.append(modal)
        # Without a Jacobian function Exudyn differentiates this object numerically
        # (one residual per coordinate: 33 ms per Jacobian at 204 coordinates, 80% of
        # the run). With one, it adds K and D analytically and the function only
        # supplies the (zero) force-derivative part.
        zero = np.zeros_like(rm.K)
        self._keep_jac = lambda mbs_, t, i, q, q_t, fq, fqt: zero
        obj = mbs.AddObject(eii.ObjectGenericODE2(nodeNumbers=nodes, massMatrix=rm.M,
                                                  stiffnessMatrix=rm.K,
                                                  dampingMatrix=self.damping_matrix(),
                                                  jacobianUserFunction=self._keep_jac))
        return FlexibleBlockHandles(markers=markers, patch_nodes=nodes[:-1], modal_node=modal,
                                    object_number=obj, sensor_names=list(rm.sensor_names),
                                    sensor_rows=np.asarray(rm.sensor_rows), n_boundary=nb)


@dataclass
class FlexibleBlockHandles:
    """What :meth:`FlexibleBlock.add_to_mbs` returns (implements ``BlockHandles``)."""
    markers: dict
    patch_nodes: list
    modal_node: int
    object_number: int
    sensor_names: list
    sensor_rows: np.ndarray
    n_boundary: int
    sensors: list = field(default_factory=list)

    def patch_marker(self, cyl: int, point: str) -> tuple[int, np.ndarray]:
        if point not in PATCH_POINTS:
            raise ConfigError("point", point, "one of " + ", ".join(PATCH_POINTS))
        key = (int(cyl), point)
        if key not in self.markers:
            raise ConfigError("cyl", cyl, f"one of {sorted({c for c, _ in self.markers})}")
        mk, ref = self.markers[key]
        return mk, ref.copy()

    def add_sensors(self, mbs, write_period_s: float) -> None:
        """Store the accelerations of every block coordinate every ``write_period_s`` s."""
        import exudyn as exu
        import exudyn.itemInterface as eii

        check_positive("write_period_s", write_period_s)
        self.sensors = []
        for nd in self.patch_nodes + [self.modal_node]:
            self.sensors.append(mbs.AddSensor(eii.SensorNode(
                nodeNumber=nd, storeInternal=True, writeToFile=False,
                outputVariableType=exu.OutputVariableType.Coordinates_tt)))
        # Exudyn writes all sensors at solution.sensors.writePeriod (one global setting):
        # the engine model sets it; accelerations() thins denser data to this period.
        self._write_period = float(write_period_s)

    def coordinates_tt(self, mbs) -> tuple[np.ndarray, np.ndarray]:
        """(times (n,), block accelerations (n, r)) from the stored sensors."""
        if not self.sensors:
            raise ConfigError("sensors", None, "add_sensors(mbs, write_period_s) before solving")
        data = [np.asarray(mbs.GetSensorStoredData(s)) for s in self.sensors]
        n = min(len(d) for d in data)
        t = data[0][:n, 0]
        q = np.hstack([d[:n, 1:] for d in data])
        period = getattr(self, "_write_period", None)
        if period and len(t) > 1 and np.median(np.diff(t)) < 0.75 * period:
            grid = np.arange(t[0], t[-1] + 0.5 * period, period)
            half = 0.5 * np.median(np.diff(t))  # nearest stored instant to each grid time
            idx = np.clip(np.searchsorted(t, grid - half), 0, len(t) - 1)
            t, q = t[idx], q[idx]
        return t, q

    def accelerations(self, mbs) -> dict[str, np.ndarray]:
        if not self.sensors:
            return {}
        _, q = self.coordinates_tt(mbs)
        a = q @ self.sensor_rows.T
        return {name: a[:, i].copy() for i, name in enumerate(self.sensor_names)}

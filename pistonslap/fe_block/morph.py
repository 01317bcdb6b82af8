"""A fixed-topology, morphable FE model of the bare block for model updating.

Re-meshing at every trial thickness makes frequencies jump with the mesh
(a non-smooth objective). Here the block is meshed once at the starting
geometry and thickness changes move the mesh nodes (mesh morphing): every
updating parameter has a fixed displacement field ``G_k`` (per unit change,
m/m) and the mesh is deformed by ``sum_k (p_k - p0_k) G_k`` before K and M
are re-assembled on the same NGsolve bilinear forms that Exudyn's FEM import
builds. Frequencies are then smooth functions of the parameters.

Morph fields (global frame of :mod:`.interface`; all piecewise linear):

* ``side_wall_thickness``: x moves by ``sign(x) * ramp((|x| - x_inner) / t)``,
  so the outer wall face moves out and the inner face stays; the mounting
  feet move out whole (blended over their height), so their clamped
  undersides keep their size as a re-meshed block's would. (Without that
  the morphed model sat 0.1-0.4 % stiffer than a re-meshed one.)
* ``deck_thickness``: the jacket top (deck underside) moves down, deck top
  stays; a hat function in y between the jacket floor and the deck top.
* ``floor_thickness``: the jacket floor's underside (crankcase roof) moves
  down with the liner extensions below it; ramps to zero above the main
  bearings.

The model is the *bare* block (no rigid patches): a measured block has no
pistons in it. Feet are clamped, as in :mod:`.fe`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..config import ConfigError
from .config import BlockConfig
from .fe import _node_set
from .geometry import mesh_block, outer_half_width

#: parameters that have a morph field (fields of :class:`.config.BlockGeometry`)
MORPH_PARAMETERS = ("side_wall_thickness", "deck_thickness", "floor_thickness")


def _ramp(s):
    return np.clip(s, 0.0, 1.0)


def morph_field(name: str, cfg: BlockConfig, bore: float, pts: np.ndarray) -> np.ndarray:
    """Displacement (n, 3) m per m of parameter change at points ``pts`` (n, 3) m."""
    g = cfg.geometry
    x, y = pts[:, 0], pts[:, 1]
    d = np.zeros_like(pts)
    if name == "side_wall_thickness":
        xo = outer_half_width(cfg, bore)
        xi = xo - g.side_wall_thickness
        wall = _ramp((np.abs(x) - xi) / g.side_wall_thickness)
        # the feet move out whole (their clamped undersides keep their size), blended
        # over the foot height into the wall's ramp above
        s = _ramp((g.skirt_bottom - y) / g.foot_height)
        d[:, 0] = np.sign(x) * (wall + (1.0 - wall) * s)
    elif name == "deck_thickness":
        yj = g.deck_height - g.deck_thickness  # deck underside
        up = _ramp((y - g.jacket_bottom) / (yj - g.jacket_bottom))
        down = _ramp((g.deck_height - y) / g.deck_thickness)
        d[:, 1] = -np.where(y <= yj, up, down)
    elif name == "floor_thickness":
        ycc = g.jacket_bottom - g.floor_thickness  # crankcase roof
        y_ext = ycc - g.liner_extension
        y0 = g.bearing_radius + 0.25 * (y_ext - g.bearing_radius)  # keep the bearing bores round
        below = _ramp((y - y0) / (y_ext - y0))
        above = _ramp((g.jacket_bottom - y) / g.floor_thickness)
        d[:, 1] = -np.where(y <= ycc, below, above)
    else:
        raise ConfigError("parameters", name, "one of " + ", ".join(MORPH_PARAMETERS))
    return d


@dataclass
class ModalResult:
    """Clamped-block modes: ``freq_hz`` (m,), ``shapes`` (N_free, m) mass-normalised,
    ``residual`` (m,) relative eigen-residual norms, ``seconds``."""
    freq_hz: np.ndarray
    shapes: np.ndarray
    residual: np.ndarray
    seconds: float


class MorphableBlock:
    """The bare, clamped block meshed once and morphed for parameter changes.

    Parameters
    ----------
    config : BlockConfig (its mesh sizes are used; accelerometers are ignored)
    bore, cylinder_spacing : m; n_cylinders
    parameters : names from :data:`MORPH_PARAMETERS`
    sensor_points : (k, 3) m, points where the mesh is refined to ``mesh.maxh_sensor``
        (the test wireframe, so a mesh node sits close to every measured point)
    """

    def __init__(self, config: BlockConfig, bore: float, cylinder_spacing: float, n_cylinders: int,
                 parameters=("side_wall_thickness", "deck_thickness"), sensor_points=None):
        import exudyn.FEM as efem
        import ngsolve as ngs

        for p in parameters:
            if p not in MORPH_PARAMETERS:
                raise ConfigError("parameters", p, "one of " + ", ".join(MORPH_PARAMETERS))
        if len(set(parameters)) != len(parameters) or not parameters:
            raise ConfigError("parameters", list(parameters), "a non-empty list of distinct names")
        t0 = time.perf_counter()
        self.config = config
        self.bore, self.cylinder_spacing, self.n_cylinders = float(bore), float(cylinder_spacing), int(n_cylinders)
        self.parameters = tuple(parameters)
        self.p0 = np.array([getattr(config.geometry, p) for p in self.parameters])
        self.mesh = mesh_block(config, bore, cylinder_spacing, n_cylinders, sensor_points)
        self.fem = efem.FEMinterface()
        m = config.material
        self._bfM, self._bfK, self._fes = self.fem.ImportMeshFromNGsolve(
            self.mesh, density=m.density, youngsModulus=m.youngs_modulus,
            poissonsRatio=m.poissons_ratio, meshOrder=config.mesh.order)
        self.nodes0 = np.asarray(self.fem.GetNodePositionsAsArray())
        n = len(self.nodes0)
        self.n_nodes = n
        # NGsolve orders x0..xn y0..yn z0..zn; Exudyn (and we) interleave x0 y0 z0 x1 ...
        self._perm = (np.arange(3)[None, :] * n + np.arange(n)[:, None]).ravel()
        clamped = np.zeros(n, bool)
        clamped[_node_set(self.fem, "foot")] = True
        self.free_nodes = np.where(~clamped)[0]
        self.free_dofs = (3 * self.free_nodes[:, None] + np.arange(3)).ravel()
        self.outer_nodes = np.setdiff1d(_node_set(self.fem, "outer"), np.where(clamped)[0])
        # morph fields interpolated into an order-2 vector space on the mesh
        self._defspace = ngs.VectorH1(self.mesh, order=config.mesh.order)
        self._deform = ngs.GridFunction(self._defspace)
        self._field_vecs = {}
        self._fields = [self._field(p) for p in self.parameters]
        self._node_fields = np.stack([morph_field(p, config, bore, self.nodes0) for p in self.parameters])
        self.build_seconds = time.perf_counter() - t0
        self._cache = {}

    # ------------------------------------------------------------------ matrices
    def node_positions(self, p) -> np.ndarray:
        """Node positions (n, 3) m of the morphed mesh at parameters ``p``."""
        dp = np.asarray(p, float) - self.p0
        return self.nodes0 + np.tensordot(dp, self._node_fields, axes=1)

    def _field(self, name: str) -> np.ndarray:
        """Coefficients of the morph field of ``name`` in the deformation space (cached)."""
        import ngsolve as ngs

        if name not in self._field_vecs:
            if name not in MORPH_PARAMETERS:
                raise ConfigError("parameters", name, "one of " + ", ".join(MORPH_PARAMETERS))
            gf = ngs.GridFunction(self._defspace)
            gf.Set(_MorphCF(name, self.config, self.bore, ngs))
            self._field_vecs[name] = gf.vec.FV().NumPy().copy()
        return self._field_vecs[name]

    def matrices(self, p, extra=None) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """Clamped (K, M) on the free DOFs (interleaved), morphed to ``p`` (m).

        ``extra = (name, dv)``: also change the morphable geometry field ``name``
        (not necessarily one of the updated parameters) by ``dv`` m.
        """
        import ngsolve as ngs

        key = tuple(np.round(np.asarray(p, float), 12)) + ((extra[0], round(float(extra[1]), 12)) if extra else ())
        if key in self._cache:
            return self._cache[key]
        self._check(p)
        dp = np.asarray(p, float) - self.p0
        vec = self._deform.vec.FV().NumPy()
        vec[:] = 0.0
        for d, f in zip(dp, self._fields):
            vec += d * f
        if extra:
            vec += float(extra[1]) * self._field(extra[0])
        self.mesh.SetDeformation(self._deform)
        try:
            with ngs.TaskManager():
                self._bfK.Assemble()
                self._bfM.Assemble()
            K = sp.csr_matrix(self._bfK.mat.CSR(), copy=True)
            M = sp.csr_matrix(self._bfM.mat.CSR(), copy=True)
        finally:
            self.mesh.UnsetDeformation()
        idx = self._perm[self.free_dofs]
        K = K[idx][:, idx].tocsr()
        M = M[idx][:, idx].tocsr()
        if len(self._cache) > 6:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = (K, M)
        return K, M

    def _check(self, p):
        p = np.asarray(p, float)
        if p.shape != self.p0.shape:
            raise ConfigError("parameters", p.tolist(), f"{len(self.p0)} values for {list(self.parameters)}")
        for name, v, v0 in zip(self.parameters, p, self.p0):
            if not 0.5 * v0 <= v <= 1.5 * v0:
                raise ConfigError(name, float(v), f"within +-50% of the meshed value {v0} (morph limit)")

    # ------------------------------------------------------------------ sensors
    def dof_rows(self, points, dirs) -> sp.csr_matrix:
        """Rows (k, N_free) picking the displacement along ``dirs`` at the outer-surface
        node nearest each of ``points`` (k, 3) m (nearest on the morphed-to-nothing mesh)."""
        pts = np.atleast_2d(np.asarray(points, float))
        dirs = np.atleast_2d(np.asarray(dirs, float))
        col_of = np.full(self.n_nodes, -1)
        col_of[self.free_nodes] = np.arange(len(self.free_nodes))
        rows, cols, vals = [], [], []
        self.sensor_nodes = []
        for k, (pt, d) in enumerate(zip(pts, dirs)):
            dist = np.linalg.norm(self.nodes0[self.outer_nodes] - pt, axis=1)
            node = self.outer_nodes[np.argmin(dist)]
            if dist.min() > max(0.02, 0.6 * self.config.mesh.maxh):
                raise ConfigError(f"points[{k}]", pt.round(4).tolist(), "a point on the block's outer side walls")
            self.sensor_nodes.append(int(node))
            d = d / np.linalg.norm(d)
            for j in range(3):
                rows.append(k)
                cols.append(3 * col_of[node] + j)
                vals.append(d[j])
        return sp.csr_matrix((vals, (rows, cols)), shape=(len(pts), 3 * len(self.free_nodes)))

    # ------------------------------------------------------------------ modes
    def modes(self, p, n_modes: int) -> ModalResult:
        """Lowest ``n_modes`` modes at ``p`` (shift-invert Lanczos on NGsolve's sparse Cholesky)."""
        from threadpoolctl import threadpool_limits

        from .reduction import _Factor

        t0 = time.perf_counter()
        K, M = self.matrices(p)
        fac = _Factor(K)
        op = spla.LinearOperator(K.shape, matvec=fac.solve, dtype=float)
        with threadpool_limits(1):  # ARPACK's small BLAS calls thrash on a busy machine
            w2, phi = spla.eigsh(K, k=n_modes, M=M, sigma=0.0, OPinv=op, which="LM", tol=1e-10)
        o = np.argsort(w2)
        w2, phi = w2[o], phi[:, o]
        phi = phi / np.sqrt(np.einsum("ij,ij->j", phi, M @ phi))
        res = _residual(K, M, w2, phi)
        return ModalResult(np.sqrt(np.clip(w2, 0, None)) / (2 * np.pi), phi, res, time.perf_counter() - t0)

    def frequency_sensitivity(self, p, result: ModalResult, rel_step: float = 1e-3,
                              names=None) -> np.ndarray:
        """d f_i / d q_k (Hz/m), shape (m, n_names), from the eigenvalue derivative
        phi^T (dK - lambda dM) phi with dK, dM by a forward difference of the assembly.

        ``names``: morphable geometry fields to differentiate (default the updated
        parameters); others than those are screened at ``p`` without being updated.
        """
        p = np.asarray(p, float)
        names = self.parameters if names is None else tuple(names)
        K, M = self.matrices(p)
        lam = (2 * np.pi * result.freq_hz) ** 2
        out = np.zeros((len(lam), len(names)))
        for k, name in enumerate(names):
            h = rel_step * getattr(self.config.geometry, name)
            if name in self.parameters:
                pk = p.copy()
                pk[self.parameters.index(name)] += h
                K1, M1 = self.matrices(pk)
            else:
                K1, M1 = self.matrices(p, extra=(name, h))
            dK, dM = (K1 - K) / h, (M1 - M) / h
            phi = result.shapes
            dlam = np.einsum("ij,ij->j", phi, dK @ phi) - lam * np.einsum("ij,ij->j", phi, dM @ phi)
            out[:, k] = dlam / (2 * (2 * np.pi) ** 2 * np.maximum(result.freq_hz, 1e-9))
        return out


def _residual(K, M, w2, phi):
    r = K @ phi - (M @ phi) * w2
    return np.linalg.norm(r, axis=0) / np.maximum(np.linalg.norm(K @ phi, axis=0), 1e-300)


class _MorphCF:
    """Build an NGsolve CoefficientFunction of a morph field (piecewise linear in x, y)."""

    def __new__(cls, name, cfg, bore, ngs):
        g = cfg.geometry

        def ramp(e):
            return ngs.IfPos(e, ngs.IfPos(e - 1.0, 1.0, e), 0.0)

        x, y = ngs.x, ngs.y
        zero = ngs.CoefficientFunction(0.0)
        if name == "side_wall_thickness":
            xo = outer_half_width(cfg, bore)
            xi = xo - g.side_wall_thickness
            t = g.side_wall_thickness
            s = ramp((g.skirt_bottom - y) / g.foot_height)
            wp, wm = ramp((x - xi) / t), ramp((-x - xi) / t)
            dx = ngs.IfPos(x, wp + (1.0 - wp) * s, -(wm + (1.0 - wm) * s))
            return ngs.CoefficientFunction((dx, zero, zero))
        if name == "deck_thickness":
            yj = g.deck_height - g.deck_thickness
            up = ramp((y - g.jacket_bottom) / (yj - g.jacket_bottom))
            down = ramp((g.deck_height - y) / g.deck_thickness)
            return ngs.CoefficientFunction((zero, -ngs.IfPos(y - yj, down, up), zero))
        if name == "floor_thickness":
            ycc = g.jacket_bottom - g.floor_thickness
            y_ext = ycc - g.liner_extension
            y0 = g.bearing_radius + 0.25 * (y_ext - g.bearing_radius)
            below = ramp((y - y0) / (y_ext - y0))
            above = ramp((g.jacket_bottom - y) / g.floor_thickness)
            return ngs.CoefficientFunction((zero, -ngs.IfPos(y - ycc, above, below), zero))
        raise ConfigError("parameters", name, "one of " + ", ".join(MORPH_PARAMETERS))

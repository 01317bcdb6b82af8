"""Full FE model of the block: mass/stiffness through ``exudyn.FEM``, feet clamped,
rigid contact patches as interface nodes.

Shapes: ``n`` mesh nodes, DOFs interleaved x0 y0 z0 x1 ... (3n). The
"patched" model keeps every free DOF except the patch nodes', which are
replaced by 3 translations per patch (a rigid, translation-only patch,
RBE2-like): ``u_full_free = P @ u_patched``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..config import ConfigError
from .config import BlockConfig
from .geometry import mesh_block
from .interface import PATCH_POINTS, patch_reference_position


@dataclass
class FullModel:
    """Clamped, patched full FE model (sparse, SI units).

    Attributes
    ----------
    M, K : csr (N, N) on the patched DOFs; the last ``3 * n_patches`` DOFs are
        the patch translations (patch order = ``patch_keys``).
    patch_keys : list of (cyl, point)
    patch_positions : (n_patches, 3) m
    patch_node_counts : (n_patches,) mesh nodes tied into each patch
    sensor_names : list of str
    sensor_rows : (n_sensors, N) sparse, acceleration along each axis = rows @ u_tt
    sensor_positions : (n_sensors, 3) m (the mesh node used)
    n_nodes, n_dof_free : sizes of the mesh and of the clamped model
    """
    M: sp.csr_matrix
    K: sp.csr_matrix
    patch_keys: list
    patch_positions: np.ndarray
    patch_node_counts: np.ndarray
    sensor_names: list
    sensor_rows: sp.csr_matrix
    sensor_positions: np.ndarray
    n_nodes: int
    n_dof_free: int
    mesh_seconds: float = 0.0
    assemble_seconds: float = 0.0

    @property
    def n_boundary(self) -> int:
        return 3 * len(self.patch_keys)


def assemble_fe(cfg: BlockConfig, bore: float, cylinder_spacing: float, n_cylinders: int):
    """Mesh and assemble. Returns ``(fem, mesh_seconds, assemble_seconds)`` (``exudyn.FEM.FEMinterface``)."""
    import time

    import exudyn.FEM as efem

    t0 = time.perf_counter()
    sensors = np.array([a.position for a in cfg.accelerometers]) if cfg.accelerometers else None
    mesh = mesh_block(cfg, bore, cylinder_spacing, n_cylinders, sensors)
    t1 = time.perf_counter()
    fem = efem.FEMinterface()
    m = cfg.material
    fem.ImportMeshFromNGsolve(mesh, density=m.density, youngsModulus=m.youngs_modulus,
                              poissonsRatio=m.poissons_ratio, meshOrder=cfg.mesh.order)
    t2 = time.perf_counter()
    return fem, t1 - t0, t2 - t1


def _node_set(fem, name: str) -> np.ndarray:
    out = [np.asarray(s["NodeNumbers"], dtype=int) for s in fem.nodeSets if s["Name"] == name]
    if not out:
        raise ConfigError("mesh boundary", name, "a named face of the block geometry")
    return np.unique(np.concatenate(out))


def build_full_model(cfg: BlockConfig, bore: float, cylinder_spacing: float, n_cylinders: int,
                     patch_heights_m: tuple[float, float], *, with_patches: bool = True,
                     fem=None) -> FullModel:
    """Clamped full model with rigid patches (``with_patches=False``: bare block,
    patches then only located, not tied; the boundary set is empty)."""
    times = (0.0, 0.0)
    if fem is None:
        fem, *times = assemble_fe(cfg, bore, cylinder_spacing, n_cylinders)
    pos = np.asarray(fem.GetNodePositionsAsArray())
    n = len(pos)
    K = sp.csr_matrix(fem.GetStiffnessMatrix())
    M = sp.csr_matrix(fem.GetMassMatrix())

    feet = _node_set(fem, "foot")
    clamped = np.zeros(n, bool)
    clamped[feet] = True

    keys, refs, groups = [], [], []
    r = cfg.reduction.patch_radius
    for cyl in range(1, n_cylinders + 1):
        bore_nodes = _node_set(fem, f"bore{cyl}")
        for point in PATCH_POINTS:
            ref = patch_reference_position(cyl, point, bore=bore, cylinder_spacing=cylinder_spacing,
                                           patch_heights_m=patch_heights_m)
            d = np.linalg.norm(pos[bore_nodes] - ref, axis=1)
            sel = bore_nodes[d <= r]
            if len(sel) < 3:  # coarse mesh: take the nearest few so the patch is never a point
                sel = bore_nodes[np.argsort(d)[:3]]
            keys.append((cyl, point))
            refs.append(ref)
            groups.append(sel)
    in_patch = np.full(n, -1)
    if with_patches:
        for k, g in enumerate(groups):
            if np.any(in_patch[g] >= 0):
                raise ConfigError("reduction.patch_radius", r, "small enough that patches do not overlap")
            in_patch[g] = k

    # map free DOFs -> patched DOFs. ties "xyz": every patch node moves with the patch
    # (rigid translation); "x": patch nodes share only the x (contact) displacement and
    # the patch's y, z are those of its centre node (less stiffening of thin walls).
    n_p = len(keys) if with_patches else 0
    ties = getattr(cfg.reduction, "patch_ties", "xyz")
    centre = np.full(n, False)
    if with_patches:
        for k, g in enumerate(groups):
            centre[g[np.argmin(np.linalg.norm(pos[g] - refs[k], axis=1))]] = True
    free_nodes = np.where(~clamped)[0]
    dof_node = np.repeat(free_nodes, 3)
    dof_dir = np.tile(np.arange(3), len(free_nodes))
    k_of = in_patch[dof_node]
    tied = (k_of >= 0) & ((ties == "xyz") | (dof_dir == 0) | centre[dof_node])
    n_int = int(np.sum(~tied))
    cols = np.empty(len(dof_node), int)
    cols[~tied] = np.arange(n_int)
    cols[tied] = n_int + 3 * k_of[tied] + dof_dir[tied]
    rows = 3 * dof_node + dof_dir
    P = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * n, n_int + 3 * n_p))
    Kp = (P.T @ K @ P).tocsr()
    Mp = (P.T @ M @ P).tocsr()

    # accelerometers: nearest node on the outer faces, acceleration along the axis
    # any outside surface but the bores and the clamped feet (outer walls, ends, deck, ...)
    outer = np.unique(np.concatenate([np.asarray(st["NodeNumbers"], int) for st in fem.nodeSets
                                      if not st["Name"].startswith("bore") and st["Name"] != "foot"]))
    s_rows, s_pos, names = [], [], []
    for a in cfg.accelerometers:
        node = outer[np.argmin(np.linalg.norm(pos[outer] - np.asarray(a.position), axis=1))]
        if clamped[node]:
            raise ConfigError(f"accelerometers.{a.name}.position", list(a.position), "a point off the feet")
        axis = np.asarray(a.axis, float) / np.linalg.norm(a.axis)
        e = np.zeros(3 * n)
        e[3 * node:3 * node + 3] = axis
        s_rows.append(sp.csr_matrix(e) @ P)
        s_pos.append(pos[node])
        names.append(a.name)
    S = sp.vstack(s_rows).tocsr() if s_rows else sp.csr_matrix((0, P.shape[1]))
    return FullModel(M=Mp, K=Kp, patch_keys=keys if with_patches else [],
                     patch_positions=np.array(refs) if with_patches else np.zeros((0, 3)),
                     patch_node_counts=np.array([len(g) for g in groups]) if with_patches else np.zeros(0, int),
                     sensor_names=names, sensor_rows=S, sensor_positions=np.array(s_pos),
                     n_nodes=n, n_dof_free=3 * len(free_nodes),
                     mesh_seconds=float(times[0]), assemble_seconds=float(times[1]))

"""Parametric block solid (netgen OCC) and its tetrahedral mesh.

Named faces: ``bore1..boreN`` (liner running surfaces), ``foot`` (the pad
undersides, clamped), ``outer`` (outside of the side walls, where
accelerometers go); everything else is ``free``.
"""
from __future__ import annotations

import numpy as np

from .config import BlockConfig


def outer_half_width(cfg: BlockConfig, bore: float) -> float:
    """x of the outer side-wall surface (m)."""
    g = cfg.geometry
    return bore / 2 + g.liner_thickness + g.jacket_width + g.side_wall_thickness


def block_extent_z(cfg: BlockConfig, cylinder_spacing: float, n_cylinders: int) -> tuple[float, float]:
    g = cfg.geometry
    half = cylinder_spacing / 2 + g.bulkhead_thickness / 2 + g.end_wall
    return -half, (n_cylinders - 1) * cylinder_spacing + half


def build_shape(cfg: BlockConfig, bore: float, cylinder_spacing: float, n_cylinders: int):
    """OCC solid of the block in the global engine frame (m)."""
    from netgen.occ import Axes, Box, Cylinder, Pnt, Y, Z

    g = cfg.geometry
    xo = outer_half_width(cfg, bore)
    xi = xo - g.side_wall_thickness
    z0, z1 = block_extent_z(cfg, cylinder_spacing, n_cylinders)
    y_cc_top = g.jacket_bottom - g.floor_thickness
    y_jacket_top = g.deck_height - g.deck_thickness
    big = 1.0

    body = Box(Pnt(-xo, g.skirt_bottom, z0), Pnt(xo, g.deck_height, z1))
    # crankcase: open at the bottom, closed by the end walls in z
    zc0, zc1 = z0 + g.end_wall, z1 - g.end_wall
    body = body - Box(Pnt(-xi, g.skirt_bottom - 0.01, zc0), Pnt(xi, y_cc_top, zc1))
    # water jacket between liners and side walls, under the deck, above the floor
    jacket = Box(Pnt(-xi, g.jacket_bottom, zc0), Pnt(xi, y_jacket_top, zc1))
    r_liner = bore / 2 + g.liner_thickness
    for i in range(n_cylinders):
        zc = i * cylinder_spacing
        jacket = jacket - Cylinder(Axes(Pnt(0, g.jacket_bottom - 0.01, zc), Y), r_liner, big)
    body = body - jacket
    # bulkheads in the crankcase at the half-spacings, with the main-bearing bore
    for i in range(n_cylinders + 1):
        zb = (i - 0.5) * cylinder_spacing
        plate = Box(Pnt(-xi, g.skirt_bottom, zb - g.bulkhead_thickness / 2),
                    Pnt(xi, y_cc_top, zb + g.bulkhead_thickness / 2))
        plate = plate - Cylinder(Axes(Pnt(0, 0, zb - 0.1), Z), g.bearing_radius, 0.2)
        body = body + plate
    # liner extensions below the floor
    y_ext = y_cc_top - g.liner_extension
    for i in range(n_cylinders):
        zc = i * cylinder_spacing
        body = body + Cylinder(Axes(Pnt(0, y_ext, zc), Y), r_liner, g.liner_extension + 0.001)
    # bores
    for i in range(n_cylinders):
        zc = i * cylinder_spacing
        cyl = Cylinder(Axes(Pnt(0, y_ext - 0.01, zc), Y), bore / 2, big)
        cyl.faces.name = f"bore{i + 1}"
        body = body - cyl
    # mounting feet under the pan rail at the four corners
    feet = []
    fs = g.foot_size
    for sx in (-1, 1):
        for zf in (z0, z1 - fs):
            x0 = xo - fs if sx > 0 else -xo
            foot = Box(Pnt(x0, g.skirt_bottom - g.foot_height, zf),
                       Pnt(x0 + fs, g.skirt_bottom + 1e-4, zf + fs))
            feet.append(foot)
    for foot in feet:
        body = body + foot
    _name_faces(body, cfg, xo)
    return body


def _name_faces(body, cfg, xo):
    """Name the foot and outer faces by position (bore names ride on the cutting tools)."""
    g = cfg.geometry
    y_foot = g.skirt_bottom - g.foot_height
    tol = 1e-5  # OCC bounding boxes carry a small tolerance margin
    for f in body.faces:
        if f.name and f.name.startswith("bore"):
            continue
        (x0, y0, z0), (x1, y1, z1) = [tuple(p) for p in (f.bounding_box[0], f.bounding_box[1])]
        if abs(y1 - y_foot) < tol and abs(y0 - y_foot) < tol:
            f.name = "foot"
        elif (abs(x0 - xo) < tol and abs(x1 - xo) < tol) or (abs(x0 + xo) < tol and abs(x1 + xo) < tol):
            f.name = "outer"
        else:
            f.name = "free"


def mesh_block(cfg: BlockConfig, bore: float, cylinder_spacing: float, n_cylinders: int,
               sensor_points: np.ndarray | None = None):
    """Tetrahedral mesh (``ngsolve.Mesh``, first order; the FE import raises the order).

    Global size ``cfg.mesh.maxh``, ``maxh_bore`` on the bore faces and
    ``maxh_sensor`` near each point of ``sensor_points`` (k, 3).
    """
    import ngsolve as ngs
    from netgen import meshing
    from netgen.occ import OCCGeometry

    shape = build_shape(cfg, bore, cylinder_spacing, n_cylinders)
    for i in range(n_cylinders):
        shape.faces[f"bore{i + 1}"].maxh = cfg.mesh.maxh_bore
    geo = OCCGeometry(shape)
    mp = meshing.MeshingParameters(maxh=cfg.mesh.maxh, grading=cfg.mesh.grading)
    if sensor_points is not None:
        for p in np.atleast_2d(sensor_points):
            for dx in (-1, 0, 1):  # a small cluster so the refinement covers a patch
                mp.RestrictH(x=float(p[0]), y=float(p[1]), z=float(p[2] + dx * cfg.mesh.maxh_sensor),
                             h=cfg.mesh.maxh_sensor)
    ngmesh = geo.GenerateMesh(mp=mp)
    return ngs.Mesh(ngmesh)

"""Model updating of the block against "measured" FRFs of a block the fit never sees.

Default suite: a one-cylinder slice, one thickness (side wall), coarse mesh,
through the ``update-block`` code path (files in, report out). The full
proof (four cylinders, two thicknesses, the seed's 10-DOF wireframe) is the
slow test at the bottom and ``benchmarks/bench_fe_block_update.py``.
"""
import json
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("ngsolve")
pytest.importorskip("exudyn")
pytest.importorskip("sdypy.EMA")

from pistonslap.config import ConfigError  # noqa: E402
from pistonslap.fe_block.config import BlockConfig, BlockMesh, load_block_config  # noqa: E402
from pistonslap.fe_block.frf_set import write_frf_set  # noqa: E402
from pistonslap.fe_block.updating import simulate_measured_frf  # noqa: E402

BORE, SPACING = 0.086, 0.096
MESH = BlockMesh(maxh=0.05, maxh_bore=0.05, maxh_sensor=0.012, grading=0.8)


def _block_yaml(tmp_path, cfg):
    import yaml

    from pistonslap.config import to_mapping

    p = tmp_path / "start.yaml"
    p.write_text(yaml.safe_dump(to_mapping(cfg), sort_keys=False))
    return p


@pytest.fixture(scope="module")
def one_cylinder_case(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("upd")
    start = BlockConfig(name="slice", mesh=MESH, accelerometers=())
    hidden = replace(start, geometry=replace(start.geometry, side_wall_thickness=0.00672))  # +12 %
    frf = simulate_measured_frf(hidden, BORE, SPACING, 1, n_modes=18, noise=0.02, seed=4)
    frf_path = write_frf_set(tmp / "measured.h5", frf)
    return tmp, start, frf_path


def test_update_block_recovers_side_wall(one_cylinder_case):
    from pistonslap.fe_block.update_cli import run_update

    tmp, start, frf_path = one_cylinder_case
    out = tmp / "report"
    data = run_update(_block_yaml(tmp, start), [frf_path], out, parameters="side_wall_thickness",
                      maxh=MESH.maxh, grading=MESH.grading, n_cylinders=1, max_iter=3,
                      log=lambda s: None)
    t_fit = data["p_final"][0]
    assert abs(t_fit / 0.00672 - 1) < 0.02, t_fit
    before, after = data["before"], data["after"]
    # the slice's 6-DOF wireframe sees ~5 modes; one of a close pair may stay unpaired
    n_test = after["n_pairs"] + after["n_unpaired_test"]
    assert n_test >= 4 and after["n_pairs"] >= 0.75 * n_test
    assert after["min_mac"] >= 0.9
    assert after["mean_abs_df_pct"] <= 2.0 and after["max_abs_df_pct"] <= 5.0
    assert after["mean_abs_df_pct"] < before["mean_abs_df_pct"]  # the start was really off
    # the report's files, and an updated YAML that loads with the new thickness
    for name in ("report.html", "report.json", "mac_before.png", "mac_after.png", "frf_overlay.png"):
        assert (out / name).stat().st_size > 0
    assert json.loads((out / "report.json").read_text())["parameters"] == ["side_wall_thickness"]
    new = load_block_config(out / "slice_updated.yaml")
    assert new.geometry.side_wall_thickness == pytest.approx(t_fit)
    assert new.geometry.deck_thickness == start.geometry.deck_thickness
    html = (out / "report.html").read_text()
    assert "Paired modes after" in html and "Unpaired test modes" in html


def test_cli_errors(one_cylinder_case, tmp_path):
    import argparse

    from pistonslap.fe_block import update_cli

    tmp, start, frf_path = one_cylinder_case
    ap = argparse.ArgumentParser()
    update_cli.register(ap.add_subparsers())
    args = ap.parse_args(["update-block", "--block", str(_block_yaml(tmp_path, start)), str(frf_path),
                          "--out", str(tmp_path / "o"), "--parameters", "bore_paint", "--cylinders", "1"])
    with pytest.raises(ConfigError, match="bore_paint"):
        args.func(args)
    args = ap.parse_args(["update-block", "--block", str(_block_yaml(tmp_path, start)), str(frf_path),
                          "--out", str(tmp_path / "o"), "--band", "400", "9000"])
    with pytest.raises(ConfigError, match="band"):
        args.func(args)
    assert not (tmp_path / "o").exists()  # nothing half-written


def test_morph_matches_exudyn_matrices_and_sensitivities():
    """At the start parameters the morphed assembly is Exudyn's FEM import; the analytic
    frequency derivatives agree with a finite difference of the eigen-solution."""
    import scipy.sparse as sp

    from pistonslap.fe_block.morph import MorphableBlock

    cfg = BlockConfig(name="slice", mesh=MESH, accelerometers=())
    mb = MorphableBlock(cfg, BORE, SPACING, 1, parameters=("side_wall_thickness", "deck_thickness"))
    K, M = mb.matrices(mb.p0)
    Kx = sp.csr_matrix(mb.fem.GetStiffnessMatrix())[mb.free_dofs][:, mb.free_dofs]
    assert abs(K - Kx).max() <= 1e-9 * abs(Kx).max()
    r0 = mb.modes(mb.p0, 8)
    S = mb.frequency_sensitivity(mb.p0, r0)
    h = 0.02 * mb.p0[0]
    r1 = mb.modes(mb.p0 + np.array([h, 0.0]), 8)
    fd = (r1.freq_hz - r0.freq_hz) / h
    big = np.abs(S[:, 0]) > 0.2 * np.abs(S[:, 0]).max()
    assert np.allclose(S[big, 0], fd[big], rtol=0.1)
    with pytest.raises(ConfigError, match="side_wall_thickness"):
        mb.matrices(mb.p0 * np.array([2.0, 1.0]))


def test_identifiability_flags_an_invisible_parameter():
    from pistonslap.fe_block.updating import identifiability, select_parameters

    rng = np.random.default_rng(0)
    n = 20
    strong = rng.uniform(0.05, 0.15, n)            # % per %, like the side wall
    weak = 1e-4 * rng.standard_normal(n)           # a field the modes do not see
    twin = 2.0 * strong + 1e-5 * rng.standard_normal(n)  # collinear with the first
    J = np.column_stack([strong, weak, twin])
    r = 1e-3 * rng.standard_normal(n)
    d = identifiability(J[:, :2], ["a", "b"], r)
    assert d["rating"][0] == "determined" and d["rating"][1] == "not determined"
    sig = np.sqrt(np.sum(r ** 2) / (n - 2))
    assert d["std_pct"][0] == pytest.approx(100 * sig * np.sqrt(np.linalg.inv(J[:, :2].T @ J[:, :2])[0, 0]))
    assert d["singular_values"][1] < 1e-2 * d["singular_values"][0]
    assert d["leverage_pct_per_pct"][0] == pytest.approx(np.sqrt(np.mean(strong ** 2)))
    # the collinear pair is ill-conditioned; automatic selection keeps one of them only
    assert identifiability(J[:, [0, 2]], ["a", "c"], r)["condition"] > 1e3
    assert select_parameters(J, ["a", "b", "c"]) in (["a"], ["c"])
    # screening without residuals: leverage only, no ratings; unfitted names get none
    d = identifiability(J, ["a", "b", "c"], fitted=[True, False, False])
    assert "rating" not in d and len(d["singular_values"]) == 1


def test_grid_wireframe_and_shared_mesh_truth_checks():
    from pistonslap.fe_block.geometry import outer_half_width
    from pistonslap.fe_block.updating import surface_grid_wireframe

    cfg = BlockConfig(name="slice", mesh=MESH, accelerometers=())
    rp, rd, rn, ip, idr, inn = surface_grid_wireframe(cfg, BORE, SPACING, 4)
    assert len(rp) == 2 * 5 * 3 * 3 + 4 and len(ip) == 4 and len(set(rn)) == len(rn)
    assert np.allclose(np.abs(rp[:, 0]), outer_half_width(cfg, BORE))
    assert np.allclose(np.linalg.norm(rd, axis=1), 1.0)
    assert np.allclose(np.abs(idr[:, 0]), 1.0)  # shakers drive normal to the walls
    with pytest.raises(ConfigError, match="axes"):
        surface_grid_wireframe(cfg, BORE, SPACING, 4, axes="xw")
    with pytest.raises(ConfigError, match="n_references"):
        surface_grid_wireframe(cfg, BORE, SPACING, 4, n_references=3)
    # a truth sharing the model's mesh can only differ in morphable fields
    other = replace(cfg, geometry=replace(cfg.geometry, liner_thickness=0.008))
    with pytest.raises(ConfigError, match="liner_thickness"):
        simulate_measured_frf(other, BORE, SPACING, 1, mesh_from=cfg)


@pytest.mark.slow
def test_full_proof_four_cylinders(tmp_path):
    """The issue's proof: 4-cylinder block, side wall +9 % and deck -8 % hidden, 94 x 4
    accelerances (triaxial grid on both side walls, 4 shakers), 2 % noise, random modal
    damping, UFF-58 in, report out (about 5 min on the loaded shared machine).

    The measured block shares the updating model's mesh (see :mod:`update_proof`:
    the coarse mesh's own re-mesh scatter, 0.4 % mean, would otherwise swamp the
    thicknesses' 0.05-0.08 % per 1 % leverage).
    """
    from pistonslap.fe_block.update_proof import run_proof

    data = run_proof(tmp_path, log=lambda s: None)
    a = data["after"]
    assert all(data["criteria"].values()), (data["criteria"], data["errors_pct"], a)
    assert a["n_pairs"] >= 18 and a["mean_abs_df_pct"] < data["before"]["mean_abs_df_pct"]
    assert all(r == "determined" for r, f in zip(data["identifiability"]["rating"],
                                                 data["identifiability"]["fitted"]) if f)

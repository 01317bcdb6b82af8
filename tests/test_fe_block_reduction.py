"""Craig-Bampton block vs the full FE model of the same (patched, clamped) structure."""
import numpy as np
import pytest

pytest.importorskip("ngsolve")
pytest.importorskip("exudyn")

from pistonslap.fe_block.config import BlockConfig, BlockMesh  # noqa: E402
from pistonslap.fe_block.fe import build_full_model  # noqa: E402
from pistonslap.fe_block.frf import (accelerance, full_modes, mac,  # noqa: E402
                                     pair_modes, patch_force_vector)
from pistonslap.fe_block.reduction import craig_bampton  # noqa: E402

BORE, SPACING, HEIGHTS = 0.086, 0.096, (0.2, 0.16)
#: a one-cylinder slice, coarse but second order: small enough for the default suite
CFG = BlockConfig(name="test1", mesh=BlockMesh(maxh=0.06, maxh_bore=0.03, maxh_sensor=0.03, grading=0.8))


@pytest.fixture(scope="module")
def models():
    full = build_full_model(CFG, BORE, SPACING, 1, HEIGHTS)
    rm = craig_bampton(full, cutoff_hz=12000.0, keep_basis=True)
    return full, rm


def _expand(full, rm, q):
    nb = full.n_boundary
    return np.vstack([rm.basis["psi"] @ q[:nb] + rm.basis["phi"] @ q[nb:], q[:nb]])


def test_modes_reach_cutoff_and_match_full(models):
    full, rm = models
    fixed = rm.mode_hz[: len(rm.mode_hz) - full.n_boundary]  # then one correction vector per patch DOF
    assert 8000.0 < fixed[-1] <= 12000.0 and len(fixed) >= 5
    f_red, q = rm.eigen()
    n_full = int(np.sum(f_red < 6400.0)) + 4
    f_full, phi_full = full_modes(full, n_full)
    sel = f_full <= 6400.0
    phi_red = _expand(full, rm, q[:, :n_full + 4])
    pairs = pair_modes(f_full[sel], phi_full[:, sel], f_red[:n_full + 4], phi_red, min_mac=0.9)
    assert len(pairs) == int(sel.sum())  # every full mode below 6.4 kHz found, MAC >= 0.9
    for i, j, m in pairs:
        assert abs(f_red[j] / f_full[i] - 1) < 0.005, (f_full[i], f_red[j], m)


def test_patch_static_compliance_is_exact(models):
    """Constraint modes keep the wall's local compliance at the patches (no truncation loss)."""
    import scipy.sparse.linalg as spla

    full, rm = models
    nb = full.n_boundary
    F = np.column_stack([patch_force_vector(full, 1, p) for p in ("top_major", "bottom_minor")])
    u_full = spla.spsolve(full.K.tocsc(), F)[-nb:]
    Fr = np.column_stack([patch_force_vector(rm, 1, p) for p in ("top_major", "bottom_minor")])
    u_red = np.linalg.solve(rm.K, Fr)[:nb]
    assert np.allclose(u_red, u_full, rtol=1e-6, atol=1e-9 * np.abs(u_full).max())
    # and a pure-modal model (patch DOFs condensed into truncated free modes) would not be:
    assert u_full[0, 0] > 0


def test_frf_patch_to_sensor_within_2dB(models):
    """Force at a patch -> sensor acceleration, same modal damping, 400-6400 Hz.

    Full reference: mode-acceleration method on the full model's own modes to
    ~2.5x the band plus its exact static residual flexibility (a direct
    complex solve per frequency costs ~5 s here; the benchmark does a few).
    """
    import scipy.sparse.linalg as spla

    full, rm = models
    zeta = 0.02
    freqs = np.linspace(400.0, 6400.0, 301)
    w = 2 * np.pi * freqs
    fin = patch_force_vector(full, 1, "top_major")
    s_row = full.sensor_rows.toarray()[0]
    f_full, phi = full_modes(full, 70)
    assert f_full[-1] > 2.2 * 6400.0
    wk = 2 * np.pi * f_full
    part = (s_row @ phi) * (phi.T @ fin)  # modal participation (70,)
    static_full = s_row @ spla.spsolve(full.K.tocsc(), fin)
    residual = static_full - np.sum(part / wk ** 2)
    H = (part[None, :] / (wk[None, :] ** 2 - w[:, None] ** 2 + 2j * zeta * wk[None, :] * w[:, None])).sum(1)
    A_full = -w ** 2 * (H + residual)
    D = rm.damping_matrix("modal", zeta)
    A_red = accelerance(rm.M, rm.K, D, patch_force_vector(rm, 1, "top_major")[:, None],
                        rm.sensor_rows, freqs)[:, 0, 0]
    db_full = 20 * np.log10(np.abs(A_full))
    db_red = 20 * np.log10(np.abs(A_red))
    near = db_full >= db_full.max() - 20.0
    assert near.sum() > 50
    err = np.abs(db_red - db_full)
    assert np.max(err[near]) < 2.0


def test_reciprocity_patch_sensor(models):
    """FRF patch force -> sensor acceleration equals sensor force -> patch acceleration."""
    _, rm = models
    freqs = np.array([900.0, 2500.0, 5100.0])
    D = rm.damping_matrix("modal", 0.015)
    fp = patch_force_vector(rm, 1, "bottom_major")
    fs = rm.sensor_rows[0]
    A_ps = accelerance(rm.M, rm.K, D, fp[:, None], fs[None, :], freqs)[:, 0, 0]
    A_sp = accelerance(rm.M, rm.K, D, fs[:, None], fp[None, :], freqs)[:, 0, 0]
    assert np.allclose(A_ps, A_sp, rtol=1e-8)
    assert np.all(np.abs(A_ps) > 0)


def test_modal_damping_ratio(models):
    _, rm = models
    D = rm.damping_matrix("modal", 0.015)
    f, phi = rm.eigen()
    w = 2 * np.pi * f
    z = np.diag(phi.T @ D @ phi) / (2 * w)
    assert np.allclose(z, 0.015, rtol=1e-6)


def test_mac_identity():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(30, 4))
    m = mac(a, a * 3.0)
    assert np.allclose(np.diag(m), 1.0)
    assert np.all(m <= 1 + 1e-12)


def test_a_second_reduction_gives_the_same_block(models):
    # ARPACK's default start vector is random: each build flipped some modes' signs, so the
    # reduced mass coupling and the sensor rows changed sign from one build to the next.
    # Seeded and sign-fixed, only the sparse factor's last digits differ (~1e-13).
    full, rm = models
    again = craig_bampton(full, cutoff_hz=12000.0)
    np.testing.assert_array_equal(again.mode_hz.shape, rm.mode_hz.shape)
    for a, b in ((again.M, rm.M), (again.K, rm.K), (again.sensor_rows, rm.sensor_rows)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * np.abs(b).max())

"""The skirt force law (seed Eq. 3-5): reference properties, compiled == Python, element variants agree."""
import numpy as np
import pytest

from pistonslap.engine_model import default_engine, simulate
from pistonslap.engine_model.forces import (ForceLawParams, cubic_step, python_connector_function,
                                            python_pair_function, skirt_force,
                                            symbolic_connector_function, symbolic_pair_function)
from pistonslap.engine_model.model import ModelOptions, PATCH_POINTS

P = ForceLawParams.from_engine(default_engine())
GAPS = np.linspace(-3e-5, 4e-5, 57)
RATES = np.array([-1.0, -0.05, -0.004, 0.0, 0.003, 0.05, 0.8])


def test_cubic_step_is_the_seed_blend():
    x = np.linspace(-1, 3, 401)
    y = cubic_step(x, 0.0, 2.0, 2.0, 5.0)
    assert np.all(y[x <= 0] == 2.0) and np.all(y[x >= 2] == 5.0)
    assert np.all(np.diff(y) >= 0)
    d = np.gradient(y, x)
    assert abs(d[np.argmin(abs(x - 0))]) < 0.05 and abs(d[np.argmin(abs(x - 2))]) < 0.05   # C1 at both ends
    assert cubic_step(1.0, 0.0, 2.0, 2.0, 5.0) == pytest.approx(3.5)


def test_reference_law_shape():
    film, contact = skirt_force(GAPS, 0.0 * GAPS, P)
    assert np.all(film[GAPS >= P.engage_gap] == 0) and np.all(contact[GAPS >= 0] == 0)
    assert np.all(film[GAPS < P.engage_gap] > 0)                       # spring compressed
    d = np.clip(-GAPS, 0, None)
    np.testing.assert_allclose(contact, P.contact_stiffness * d ** 1.5, rtol=1e-12)   # Eq. 4 at rest
    # Eq. 5: closing (rate < 0) stiffer by 1 + a, opening softer by 1 - a
    a = P.restitution_factor
    _, c_close = skirt_force(-1e-5, -1.0, P)
    _, c_open = skirt_force(-1e-5, 1.0, P)
    k = P.contact_stiffness * 1e-5 ** 1.5
    assert c_close == pytest.approx(k * (1 + a)) and c_open == pytest.approx(k * (1 - a))


def test_eq5_gives_the_coefficient_of_restitution():
    """A mass hitting a wall with the Hertz law alone rebounds with e (fast impact)."""
    from scipy.integrate import solve_ivp
    p = ForceLawParams(0.0, 0.0, 1e-5, 0.0, P.contact_stiffness, P.restitution, P.v_eps)
    m, v0 = 0.46, 1.0

    def rhs(t, y):
        _, c = skirt_force(y[0], y[1], p)
        return [y[1], float(c) / m]
    out = solve_ivp(rhs, (0, 4e-4), [1e-6, -v0], method="LSODA", rtol=1e-9, atol=1e-13, max_step=1e-7)
    assert out.y[0].min() < 0                       # it did hit
    v_out = out.y[1, -1]
    assert v_out / v0 == pytest.approx(P.restitution, rel=0.03)


def test_compiled_equals_python_pointwise():
    import exudyn as exu
    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    sym_cart = symbolic_connector_function(mbs, P)
    sym_pair = symbolic_pair_function(mbs, P)
    py_cart = python_connector_function(P)
    py_pair = python_pair_function(P)
    for g in GAPS:
        for v in RATES:
            film, contact = skirt_force(g, v, P)
            ref = -(film + contact)
            f_sym = sym_cart.Evaluate(mbs, 0.0, 0, [g, 0.0, 0.0], [v, 0.0, 0.0], [0, 0, 0], [0, 0, 0], [0, 0, 0])
            f_py = py_cart(mbs, 0.0, 0, [g, 0.0, 0.0], [v, 0.0, 0.0], [0, 0, 0], [0, 0, 0], [0, 0, 0])
            tol = 1e-9 * max(1.0, abs(ref))
            assert abs(f_sym[0] - ref) < tol and abs(f_py[0] - ref) < tol
            assert f_sym[1] == 0 and f_sym[2] == 0
    # a skirt line: u = lateral displacement, c = clearance; F_major(c - u) - F_minor(c + u)
    c = 5e-5
    for u in np.linspace(-8e-5, 8e-5, 41):
        for ud in RATES:
            fm, cm = skirt_force(c - u, -ud, P)
            fn, cn = skirt_force(c + u, ud, P)
            ref = (fm + cm) - (fn + cn)
            args = (mbs, 0.0, 0, u, ud, 0.0, 0.0, c, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            tol = 1e-9 * max(1.0, abs(ref))
            assert abs(sym_pair.Evaluate(*args) - ref) < tol
            assert abs(py_pair(*args) - ref) < tol


def _run(**kw):
    eng = default_engine().with_clearance_factors([3, 1, 1, 1])
    return simulate(eng, 2000.0, 80.0, cycles=1, warmup_cycles=1, options=ModelOptions(cylinders=(1,), **kw))


@pytest.fixture(scope="module")
def runs():
    return {"symbolic": _run(force_law="symbolic"), "python": _run(force_law="python"),
            "connectors": _run(skirt_elements="connectors")}


def test_compiled_equals_python_in_the_simulation(runs):
    a, b = runs["symbolic"], runs["python"]
    np.testing.assert_allclose(a["piston_x_1"].data, b["piston_x_1"].data, rtol=0, atol=1e-12)
    for p in PATCH_POINTS:
        fa, fb = a[f"contact_force_1_{p}"].data, b[f"contact_force_1_{p}"].data
        np.testing.assert_allclose(fa, fb, rtol=0, atol=1e-6 * fa.max())
    assert a["contact_force_1_top_major"].data.max() > 1000           # there were impacts


def test_cartesian_connectors_agree_with_coordinate_elements(runs):
    """Connectors to the block's patch markers (exact tilt) vs coordinate elements (small tilt).

    They differ by the second-order term l_x tilt^2 / 2 of the skirt point's
    lateral position (1 um at the 6.6 mrad this 3x-clearance case reaches).
    Measured: 1x 0.02 um / <0.05%, 3x 2.9 um / <0.8%, 6x 11 um / <1.8%.
    """
    a, b = runs["symbolic"], runs["connectors"]
    c = default_engine().radial_clearance(1) * 3
    assert np.abs(a["piston_x_1"].data - b["piston_x_1"].data).max() < 0.05 * c
    lf_a, lf_b = np.abs(a["liner_force_1"].data).max(), np.abs(b["liner_force_1"].data).max()
    assert lf_a == pytest.approx(lf_b, rel=0.02)
    for p in PATCH_POINTS:
        fa, fb = a[f"contact_force_1_{p}"].data.max(), b[f"contact_force_1_{p}"].data.max()
        assert fa == pytest.approx(fb, rel=0.02), p

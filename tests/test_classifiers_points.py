"""Values tabulated at operating points, read between and beyond them."""
import numpy as np
import pytest

from pistonslap.classifiers.points import at_points, is_point, outside_range, point_weights

GRID = np.array([[s, q] for s in (1500.0, 2000.0, 3000.0) for q in (50.0, 80.0, 110.0)])


def test_weights_are_bilinear_on_a_grid_and_one_hot_at_its_points():
    W = point_weights(GRID, [2500.0, 2000.0, 2000.3, 1750.0], [65.0, 80.0, 80.02, 95.0])
    assert W.shape == (4, 9)
    np.testing.assert_allclose(W.sum(axis=1), 1.0)
    row = dict(zip(map(tuple, GRID), W[0]))
    # 2500 rpm: half 2000, half 3000; 65 N m: half 50, half 80
    assert row[(2000.0, 50.0)] == row[(2000.0, 80.0)] == row[(3000.0, 50.0)] == row[(3000.0, 80.0)] == 0.25
    assert np.count_nonzero(W[0]) == 4
    # at a point, and within the tables' resolution of it (1 rpm, 0.1 N m): exactly that point
    i = int(np.flatnonzero((GRID == [2000.0, 80.0]).all(axis=1))[0])
    assert W[1].tolist() == W[2].tolist() == np.eye(9)[i].tolist()
    assert W[3].max() == pytest.approx(0.25)


def test_weights_clamp_outside_and_need_no_full_grid():
    W = point_weights(GRID, [800.0, 6000.0], [20.0, 200.0])
    assert W[0, 0] == 1.0 and W[1, 8] == 1.0  # (1500, 50) and (3000, 110)
    # 1500 rpm has loads 50 and 110, 3000 rpm only 80
    pts = np.array([[1500.0, 50.0], [1500.0, 110.0], [3000.0, 80.0]])
    W = point_weights(pts, [2250.0], [70.0])
    np.testing.assert_allclose(W, [[0.5 * 2 / 3, 0.5 * 1 / 3, 0.5]])


def test_at_points_interpolates_geometric_or_linear_and_keeps_points_exact():
    rng = np.random.default_rng(0)
    V = np.exp(rng.normal(size=(9, 5)))
    on = at_points(V, GRID, GRID[:, 0], GRID[:, 1], geometric=True)
    assert np.array_equal(on, V)  # bit for bit at the points
    mid = at_points(V, GRID, [2500.0], [80.0], geometric=True)[0]
    np.testing.assert_allclose(mid, np.sqrt(V[4] * V[7]), rtol=1e-12)
    C = V * np.exp(1j * rng.uniform(-np.pi, np.pi, V.shape))
    np.testing.assert_allclose(at_points(C, GRID, [2500.0], [80.0])[0], 0.5 * (C[4] + C[7]))
    assert at_points(C, GRID, [2000.0], [80.0]).dtype == complex


def test_outside_range_names_the_fields():
    assert outside_range(GRID, 2500.0, 65.0) == []
    assert outside_range(GRID, 800.0, 65.0) == ["speed_rpm"]
    assert outside_range(GRID, 3500.0, 200.0) == ["speed_rpm", "load_Nm"]
    assert outside_range(GRID, 3000.4, 110.0) == []


def test_is_point_is_not_fooled_by_clamping():
    pts = np.array([[1500.0, 50.0], [1500.0, 110.0], [3000.0, 80.0]])
    assert is_point(pts, 1500.3, 110.0) and not is_point(pts, 3000.0, 50.0)
    assert point_weights(pts, 3000.0, 50.0).max() == 1.0   # clamped to (3000, 80) all the same

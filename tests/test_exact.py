"""voxbench.exact: each operation against a case known by hand, and the C library's result bit for bit."""

import math

import numpy as np
import pytest

from voxbench import exact


@pytest.mark.parametrize(
    "name, fn",
    [
        ("sin", math.sin),
        ("cos", math.cos),
        ("tan", math.tan),
        ("arctan", math.atan),
        ("exp", math.exp),
    ],
)
def test_unary_functions_are_the_c_librarys_bit_for_bit(name, fn):
    x = np.random.default_rng(0).uniform(-3, 3, 1000)
    got = getattr(exact, name)(x)
    assert got.dtype == np.float64
    assert np.array_equal(got, np.array([fn(v) for v in x]))
    # float32 in, float32 out: evaluated in float64 and rounded once
    x32 = x.astype(np.float32)
    got32 = getattr(exact, name)(x32)
    assert got32.dtype == np.float32
    assert np.array_equal(got32, np.array([fn(float(v)) for v in x32], dtype=np.float64).astype(np.float32))


def test_domains_and_two_argument_functions():
    x = np.array([0.25, 0.5, 0.99])
    assert np.array_equal(exact.arccos(x), [math.acos(v) for v in x])
    assert np.array_equal(exact.arcsin(x), [math.asin(v) for v in x])
    assert np.array_equal(exact.log(x), [math.log(v) for v in x])
    with np.errstate(all="ignore"):
        assert np.isnan(exact.arccos(np.array([2.0]))[0])
        assert exact.log(np.array([0.0]))[0] == -np.inf
    assert exact.arctan2(1.0, -1.0) == math.atan2(1.0, -1.0) == 3 * math.pi / 4
    assert exact.hypot(3.0, 4.0) == 5.0
    assert exact.power(np.array([8.0]), 1 / 3)[0] == math.pow(8.0, 1 / 3)


def test_matmul_follows_numpys_shapes_and_rounds_in_index_order():
    rng = np.random.default_rng(1)
    A, B, v = rng.normal(size=(5, 4, 4)), rng.normal(size=(4, 4)), rng.normal(size=4)
    np.testing.assert_allclose(exact.matmul(A, B), A @ B, rtol=0, atol=1e-14)
    np.testing.assert_allclose(exact.matmul(B, v), B @ v, rtol=0, atol=1e-14)
    np.testing.assert_allclose(exact.matmul(v, B), v @ B, rtol=0, atol=1e-14)
    # by hand: the sum runs k = 0, 1, 2 left to right
    a, b = np.array([[1e16, 1.0, -1e16]]), np.array([[1.0], [1.0], [1.0]])
    assert exact.matmul(a, b)[0, 0] == (1e16 + 1.0) - 1e16 == 0.0
    with pytest.raises(ValueError, match="not aligned"):
        exact.matmul(A, rng.normal(size=(3, 3)))


def test_transforms_inverse_norm_det_solve_by_hand():
    c, s = math.cos(0.3), math.sin(0.3)
    T = np.array([[c, -s, 0, 1.0], [s, c, 0, 2.0], [0, 0, 1, 3.0], [0, 0, 0, 1]])
    p = np.array([[1.0, 0.0, 0.0]])
    np.testing.assert_allclose(exact.transform(p, T), [[c + 1, s + 2, 3]], atol=1e-15)
    np.testing.assert_allclose(exact.matmul(exact.rigid_inverse(T), T), np.eye(4), atol=1e-15)
    assert exact.norm(np.array([3.0, 4.0])) == 5.0
    assert np.array_equal(exact.norm(np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 2.0]])), [5.0, 2.0])
    assert exact.det3(np.diag([2.0, 3.0, 4.0])) == 24.0
    M = np.array([[2.0, 0, 0], [0, 4.0, 0], [1.0, 0, 1.0]])
    np.testing.assert_allclose(exact.solve3(M, np.array([2.0, 8.0, 3.0])), [1.0, 2.0, 2.0], atol=1e-15)


def test_eigh3_known_decompositions_and_sign_convention():
    # a diagonal matrix: its eigenvalues ascending, unit axes
    w, U = exact.eigh3(np.diag([3.0, 1.0, 2.0])[None])
    assert np.array_equal(w[0], [1.0, 2.0, 3.0])
    assert np.array_equal(np.abs(U[0]), [[0, 0, 1], [1, 0, 0], [0, 1, 0]])
    # a rotated one: R diag(1, 4, 9) R^T has the columns of R as eigenvectors
    c, s = math.cos(0.4), math.sin(0.4)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    C = R @ np.diag([1.0, 4.0, 9.0]) @ R.T
    w, U = exact.eigh3(C[None])
    np.testing.assert_allclose(w[0], [1, 4, 9], atol=1e-13)
    for k in range(3):
        assert abs(abs(U[0, :, k] @ R[:, k]) - 1) < 1e-13
        big = np.argmax(np.abs(U[0, :, k]))
        assert U[0, big, k] > 0  # the largest component positive
    # against LAPACK on random covariances, to rounding
    A = np.random.default_rng(2).normal(size=(200, 3, 3))
    C = A @ np.swapaxes(A, 1, 2)
    w, U = exact.eigh3(C)
    w_ref, _ = np.linalg.eigh(C)
    np.testing.assert_allclose(w, w_ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(U @ (w[:, :, None] * np.swapaxes(U, 1, 2)), C, atol=1e-12)
    np.testing.assert_allclose(np.swapaxes(U, 1, 2) @ U, np.broadcast_to(np.eye(3), C.shape), atol=1e-13)
    # a repeated eigenvalue still gives an orthonormal basis
    w, U = exact.eigh3(np.eye(3)[None] * 2.0)
    assert np.array_equal(w[0], [2.0, 2.0, 2.0]) and np.array_equal(U[0], np.eye(3))


def test_natural_cubic_spline_is_scipys_to_rounding_and_interpolates():
    from scipy.interpolate import CubicSpline

    x = np.cumsum(np.random.default_rng(3).uniform(0.4, 0.6, 200))
    y = np.random.default_rng(4).normal(size=(200, 2))
    ours, ref = exact.natural_cubic_spline(x, y), CubicSpline(x, y, axis=0, bc_type="natural")
    q = np.linspace(x[0], x[-1], 777)
    np.testing.assert_allclose(ours(q), ref(q), atol=1e-12)
    np.testing.assert_allclose(ours.derivative(2)(x[[0, -1]]), 0.0, atol=1e-12)  # natural ends
    np.testing.assert_allclose(ours(x), y, atol=1e-14)
    # by hand: through three points on a line the spline is the line
    line = exact.natural_cubic_spline(np.array([0.0, 1.0, 3.0]), np.array([[0.0], [2.0], [6.0]]))
    assert np.allclose(line(np.array([0.5, 2.0])), [[1.0], [4.0]])
    with pytest.raises(ValueError, match="increasing"):
        exact.natural_cubic_spline(np.array([0.0, 0.0]), np.zeros((2, 1)))


def test_gaussian_filter1d_is_scipys():
    from scipy.ndimage import gaussian_filter1d

    y = np.random.default_rng(5).normal(size=(300, 2))
    np.testing.assert_allclose(
        exact.gaussian_filter1d(y, 3.7, axis=0, mode="nearest"),
        gaussian_filter1d(y, 3.7, axis=0, mode="nearest"),
        atol=1e-15,
    )

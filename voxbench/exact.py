"""Platform-independent arithmetic: the operations that define a dataset, with the same bits on any x86-64 CPU.

numpy picks some of its loops at run time by the CPU (its ``*.dispatch`` sources: the float32 and
float64 transcendental functions have AVX2, AVX-512 and SVML versions that round differently),
and hands matrix products and ``numpy.linalg`` to the BLAS/LAPACK library, whose kernels are
chosen by the CPU as well (OpenBLAS's Haswell, SkylakeX, Zen, Prescott kernels accumulate in
other orders and use FMA or not). A dataset built with them differs in the last bits from one
machine to the next, and a last bit can move a point across a voxel boundary.

Everything here avoids both:

- **elementary functions** (:func:`sin`, :func:`cos`, :func:`arccos`, ...) are numpy ufuncs compiled
  by numba that call the C library's scalar functions (glibc's libm), not numpy's SIMD loops; a
  float32 argument is evaluated in float64 and rounded once, so a float32 result does not depend
  on the float32 libm either;
- **products** (:func:`matmul`, :func:`transform`, :func:`rotate`, :func:`norm`, :func:`det3`,
  :func:`solve3`) are written as elementwise multiplications and fixed-order sums, which IEEE 754
  rounds the same way everywhere; no BLAS;
- **the symmetric 3x3 eigendecomposition** (:func:`eigh3`) is a cyclic Jacobi iteration in numba
  using only + - * / and sqrt, with a fixed number of sweeps.

What is left platform-dependent: glibc picks an FMA build of ``sin``/``exp``/... on CPUs with FMA
(every x86-64 CPU since Haswell and Zen) and another on older ones; the same glibc version is
assumed (a machine with another C library may differ in rare last bits). numba is asked not to
use Intel's SVML (``NUMBA_DISABLE_INTEL_SVML``, set by ``voxbench/__init__``) and compiles with no
fast-math, so it neither vectorises these calls nor reorders sums.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_UNARY = ["float32(float32)", "float64(float64)"]  # float32 first: numpy takes the first loop its inputs cast to safely
_BINARY = ["float32(float32, float32)", "float64(float64, float64)"]


@numba.vectorize(_UNARY, cache=True)
def sin(x):
    return math.sin(np.float64(x))


@numba.vectorize(_UNARY, cache=True)
def cos(x):
    return math.cos(np.float64(x))


@numba.vectorize(_UNARY, cache=True)
def tan(x):
    return math.tan(np.float64(x))


@numba.vectorize(_UNARY, cache=True)
def arcsin(x):
    return math.asin(np.float64(x))


@numba.vectorize(_UNARY, cache=True)
def arccos(x):
    return math.acos(np.float64(x))


@numba.vectorize(_UNARY, cache=True)
def arctan(x):
    return math.atan(np.float64(x))


@numba.vectorize(_UNARY, cache=True)
def exp(x):
    return math.exp(np.float64(x))


@numba.vectorize(_UNARY, cache=True)
def log(x):
    return math.log(np.float64(x))


@numba.vectorize(_BINARY, cache=True)
def arctan2(y, x):
    return math.atan2(np.float64(y), np.float64(x))


@numba.vectorize(_BINARY, cache=True)
def power(x, y):
    return math.pow(np.float64(x), np.float64(y))


@numba.vectorize(_BINARY, cache=True)
def hypot(x, y):
    return math.hypot(np.float64(x), np.float64(y))


def deg2rad(x):
    """Degrees to radians, as numpy's (a multiplication, exact everywhere)."""
    return np.asarray(x, dtype=np.float64) * (math.pi / 180.0) if np.ndim(x) else float(x) * (math.pi / 180.0)


# --------------------------------------------------------------------------------------
# Products without BLAS
# --------------------------------------------------------------------------------------


def matmul(a, b) -> np.ndarray:
    """``a @ b`` with numpy's broadcasting rules, as elementwise products and a fixed-order sum (no BLAS).

    For the small matrices of poses and rotations (3 or 4 wide) and any number of stacked or
    row-vector operands; the sum over the shared axis runs in index order.
    """
    a, b = np.asarray(a), np.asarray(b)
    if a.ndim == 0 or b.ndim == 0:
        raise ValueError("matmul: scalar operands are not allowed, use *")
    if a.shape[-1] != b.shape[0 if b.ndim == 1 else -2]:
        raise ValueError(f"matmul: shapes {a.shape} and {b.shape} are not aligned")
    if b.ndim == 1:
        terms = a * b  # (..., n, k) * (k,)
        out = terms[..., 0].copy()
        for k in range(1, terms.shape[-1]):
            out += terms[..., k]
        return out
    if a.ndim == 1:
        a = a[None, :]
        return matmul(a, b)[..., 0, :]
    out = a[..., :, 0, None] * b[..., 0, None, :]
    for k in range(1, a.shape[-1]):
        out = out + a[..., :, k, None] * b[..., k, None, :]
    return out


def rotate(points, R) -> np.ndarray:
    """Row vectors rotated: ``points @ R.T`` for (..., 3) points and a (3, 3) rotation, without BLAS."""
    p = np.asarray(points)
    R = np.asarray(R)
    return p[..., 0, None] * R[:, 0] + p[..., 1, None] * R[:, 1] + p[..., 2, None] * R[:, 2]


def transform(points, T) -> np.ndarray:
    """Row vectors moved by a (4, 4) pose: ``points @ T[:3, :3].T + T[:3, 3]``, without BLAS."""
    T = np.asarray(T)
    return rotate(points, T[:3, :3]) + T[:3, 3]


def norm(v, axis: int = -1) -> np.ndarray:
    """Euclidean length along ``axis`` (sum of squares in index order, then sqrt); a 1-D vector gives a scalar."""
    v = np.asarray(v)
    sq = v * v
    sq = np.moveaxis(sq, axis, -1)
    out = sq[..., 0].copy() if sq.ndim > 1 else sq[0].copy()
    for k in range(1, sq.shape[-1]):
        out = out + sq[..., k]
    out = np.sqrt(out)
    return float(out) if np.ndim(out) == 0 else out


def dot(a, b, axis: int = -1) -> np.ndarray:
    """Row-wise dot product along ``axis`` in index order (no BLAS)."""
    t = np.moveaxis(np.asarray(a) * np.asarray(b), axis, -1)
    out = t[..., 0].copy()
    for k in range(1, t.shape[-1]):
        out = out + t[..., k]
    return out


def cross(a, b) -> np.ndarray:
    """Cross product of (..., 3) vectors (numpy's is elementwise too; here for one import)."""
    return np.cross(a, b)


def det3(m) -> np.ndarray:
    """Determinant of (..., 3, 3) matrices by cofactors along the first row."""
    m = np.asarray(m)
    return (
        m[..., 0, 0] * (m[..., 1, 1] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 1])
        - m[..., 0, 1] * (m[..., 1, 0] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 0])
        + m[..., 0, 2] * (m[..., 1, 0] * m[..., 2, 1] - m[..., 1, 1] * m[..., 2, 0])
    )


def solve3(m, v) -> np.ndarray:
    """``x`` with ``m x = v`` for (..., 3, 3) ``m`` and (..., 3) ``v``, by the adjugate (Cramer's rule)."""
    m, v = np.asarray(m, dtype=np.float64), np.asarray(v, dtype=np.float64)
    adj = np.empty(np.broadcast_shapes(m.shape, v.shape[:-1] + (3, 3)))
    for i in range(3):
        for j in range(3):
            r = [k for k in range(3) if k != j]
            c = [k for k in range(3) if k != i]
            minor = m[..., r[0], c[0]] * m[..., r[1], c[1]] - m[..., r[0], c[1]] * m[..., r[1], c[0]]
            adj[..., i, j] = minor if (i + j) % 2 == 0 else -minor
    return matmul(adj, v[..., None])[..., 0] / det3(m)[..., None]


def rigid_inverse(poses) -> np.ndarray:
    """Inverse of rigid (..., 4, 4) poses: ``[R^T, -R^T t]``, without BLAS or LAPACK."""
    T = np.asarray(poses, dtype=np.float64)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros(T.shape)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -matmul(Rt, T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


# --------------------------------------------------------------------------------------
# The symmetric 3x3 eigendecomposition
# --------------------------------------------------------------------------------------

JACOBI_SWEEPS = 12  # cyclic sweeps: 3x3 converges quadratically, to the last bit in 4-6


@numba.njit(cache=True)
def _jacobi3(a, w, v):
    """Cyclic Jacobi on one symmetric 3x3 ``a`` (overwritten): eigenvalues ``w`` (3,), vectors ``v`` columns."""
    for i in range(3):
        for j in range(3):
            v[i, j] = 1.0 if i == j else 0.0
    for _ in range(JACOBI_SWEEPS):
        off = a[0, 1] * a[0, 1] + a[0, 2] * a[0, 2] + a[1, 2] * a[1, 2]
        if off == 0.0:
            break
        for p in range(2):
            for q in range(p + 1, 3):
                apq = a[p, q]
                if apq == 0.0:
                    continue
                theta = (a[q, q] - a[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(3):
                    akp = a[k, p]
                    akq = a[k, q]
                    a[k, p] = c * akp - s * akq
                    a[k, q] = s * akp + c * akq
                for k in range(3):
                    apk = a[p, k]
                    aqk = a[q, k]
                    a[p, k] = c * apk - s * aqk
                    a[q, k] = s * apk + c * aqk
                a[p, q] = 0.0
                a[q, p] = 0.0
                for k in range(3):
                    vkp = v[k, p]
                    vkq = v[k, q]
                    v[k, p] = c * vkp - s * vkq
                    v[k, q] = s * vkp + c * vkq
    for i in range(3):
        w[i] = a[i, i]


@numba.njit(cache=True)
def _eigh3_batch(c, w_out, v_out):
    a = np.empty((3, 3))
    w = np.empty(3)
    v = np.empty((3, 3))
    for n in range(c.shape[0]):
        for i in range(3):
            for j in range(3):
                a[i, j] = 0.5 * (c[n, i, j] + c[n, j, i])
        _jacobi3(a, w, v)
        # ascending eigenvalues (a stable order: ties keep the lower index)
        order = np.argsort(w, kind="mergesort")
        for k in range(3):
            src = order[k]
            w_out[n, k] = w[src]
            # sign: the largest-magnitude component of each column positive (the first such on ties)
            big = 0
            for i in range(1, 3):
                if abs(v[i, src]) > abs(v[big, src]):
                    big = i
            sign = -1.0 if v[big, src] < 0.0 else 1.0
            for i in range(3):
                v_out[n, i, k] = sign * v[i, src]


def eigh3(cov) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and eigenvectors (columns) of symmetric (V, 3, 3) matrices, without LAPACK.

    The input is symmetrised (``(c + cᵀ) / 2``); each eigenvector's largest-magnitude component is
    positive. Rows must be finite (the caller masks the others).
    """
    c = np.ascontiguousarray(cov, dtype=np.float64)
    w = np.empty(c.shape[:-1])
    v = np.empty(c.shape)
    if len(c):
        _eigh3_batch(c, w, v)
    return w, v


# --------------------------------------------------------------------------------------
# Curves: the natural cubic spline and the Gaussian filter of the trajectories
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _natural_second_derivatives(x, y):
    """Second derivatives (n, d) of the natural cubic spline through (x (n,), y (n, d)): Thomas algorithm."""
    n, d = y.shape
    m = np.zeros((n, d))
    if n < 3:
        return m
    diag = np.empty(n)
    rhs = np.empty((n, d))
    for i in range(1, n - 1):
        h0 = x[i] - x[i - 1]
        h1 = x[i + 1] - x[i]
        diag[i] = 2.0 * (h0 + h1)
        for k in range(d):
            rhs[i, k] = 6.0 * ((y[i + 1, k] - y[i, k]) / h1 - (y[i, k] - y[i - 1, k]) / h0)
    # forward sweep (sub- and super-diagonals h_{i-1}, h_i)
    for i in range(2, n - 1):
        w = (x[i] - x[i - 1]) / diag[i - 1]
        diag[i] = diag[i] - w * (x[i] - x[i - 1])
        for k in range(d):
            rhs[i, k] = rhs[i, k] - w * rhs[i - 1, k]
    for k in range(d):
        m[n - 2, k] = rhs[n - 2, k] / diag[n - 2]
    for i in range(n - 3, 0, -1):
        h1 = x[i + 1] - x[i]
        for k in range(d):
            m[i, k] = (rhs[i, k] - h1 * m[i + 1, k]) / diag[i]
    return m


def natural_cubic_spline(x, y):
    """``scipy.interpolate.CubicSpline(x, y, axis=0, bc_type="natural")`` without LAPACK.

    scipy solves the spline's tridiagonal system with LAPACK's banded solver (BLAS kernels chosen
    by the CPU); here the Thomas algorithm runs in a fixed order. Returns a
    :class:`scipy.interpolate.PPoly` (evaluate it, or take ``.derivative()``), x (n,) increasing,
    y (n, d).
    """
    from scipy.interpolate import PPoly

    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    if y.ndim != 2 or len(x) != len(y) or len(x) < 2 or not np.all(np.diff(x) > 0):
        raise ValueError(f"natural_cubic_spline: x (n,) increasing and y (n, d), n >= 2; got {x.shape}, {y.shape}")
    m = _natural_second_derivatives(x, y)
    h = np.diff(x)[:, None]
    dy = np.diff(y, axis=0)
    c = np.empty((4,) + dy.shape)
    c[0] = (m[1:] - m[:-1]) / (6.0 * h)
    c[1] = m[:-1] / 2.0
    c[2] = dy / h - h * (2.0 * m[:-1] + m[1:]) / 6.0
    c[3] = y[:-1]
    return PPoly(c, x)


def gaussian_filter1d(values, sigma: float, axis: int = -1, mode: str = "reflect"):
    """``scipy.ndimage.gaussian_filter1d`` (order 0, truncate 4) with its kernel's exponentials from :func:`exp`.

    scipy builds the kernel with numpy's ``exp`` (SIMD loops chosen by the CPU); the correlation
    itself (``scipy.ndimage.correlate1d``) is plain C.
    """
    from scipy.ndimage import correlate1d

    sigma = float(sigma)
    radius = int(4.0 * sigma + 0.5)
    t = np.arange(-radius, radius + 1, dtype=np.float64)
    phi = exp(-0.5 / (sigma * sigma) * (t * t))
    phi = phi / phi.sum()
    return correlate1d(np.asarray(values, dtype=np.float64), phi[::-1], axis=axis, mode=mode, origin=0)

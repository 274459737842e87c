"""Rigid-pose maths, one owner for the simulator, the tasks and the scan solver.

Every function here is exact in the sense of :mod:`voxbench.exact`: products of tiny matrices are
summed term by term in index order, never handed to BLAS or LAPACK, so a pose is the same bits on
every CPU (docs/reproducibility.md).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from voxbench import exact
from voxbench.exact import rigid_inverse  # noqa: F401  (the pose maths' inverse; exact.py holds its kernel)

__all__ = ["make_pose", "matmul_small", "rigid_inverse", "se3_exp", "se3_log", "skew"]


def make_pose(rotation: np.ndarray | None = None, translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A 4x4 float64 homogeneous transform from a (3, 3) rotation and a (3,) translation."""
    pose = np.eye(4)
    if rotation is not None:
        pose[:3, :3] = rotation
    pose[:3, 3] = translation
    return pose


def matmul_small(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``np.matmul(a, b)`` for stacks of tiny matrices (3x3 rotations), without BLAS.

    numpy hands its operands to BLAS (OpenBLAS then rounds as its kernel for the CPU does, and
    wakes threads that spin on the cores the ray caster's own threads use); :func:`voxbench.exact.matmul`
    sums the three products in index order, the same on every CPU.
    """
    res = exact.matmul(a, b)
    if out is None:
        return res
    out[...] = res
    return out


def skew(p: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) float64 cross-product matrices ``[p]x`` (``[p]x w = p x w``)."""
    p = np.asarray(p)
    S = np.zeros(p.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -p[..., 2], p[..., 1]
    S[..., 1, 0], S[..., 1, 2] = p[..., 2], -p[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -p[..., 1], p[..., 0]
    return S


def _se3_left_jacobian_terms(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """a = (1 - cos t) / t^2 and b = (t - sin t) / t^3, by their series below 1e-4 rad."""
    small = theta < 1e-4
    t = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - theta**2 / 24, (1 - exact.cos(t)) / t**2)
    b = np.where(small, 1 / 6 - theta**2 / 120, (t - exact.sin(t)) / (t * t * t))
    return a, b


def se3_exp(twist: np.ndarray) -> np.ndarray:
    """Exponential of twists (N, 6) ``(rho, phi)`` (translation part, rotation vector) -> (N, 4, 4) poses.

    ``R = exp([phi]x)``, ``t = V(phi) rho`` with ``V = I + a [phi]x + b [phi]x^2`` (the SE(3)
    left Jacobian): ``exp(s * twist)`` is the screw motion a constant twist makes in time s.
    """
    twist = np.atleast_2d(np.asarray(twist, dtype=np.float64))
    rho, phi = twist[:, :3], twist[:, 3:]
    theta = np.linalg.norm(phi, axis=1)
    a, b = _se3_left_jacobian_terms(theta)
    k = skew(phi)
    V = np.eye(3) + a[:, None, None] * k + b[:, None, None] * exact.matmul(k, k)
    out = np.tile(np.eye(4), (len(twist), 1, 1))
    out[:, :3, :3] = Rotation.from_rotvec(phi).as_matrix()
    out[:, :3, 3] = np.einsum("nij,nj->ni", V, rho)
    return out


def se3_log(T: np.ndarray) -> np.ndarray:
    """Logarithm of a pose (4, 4) -> twist (6,) ``(rho, phi)``, the inverse of :func:`se3_exp`."""
    T = np.asarray(T, dtype=np.float64)
    phi = Rotation.from_matrix(T[:3, :3]).as_rotvec()
    a, b = _se3_left_jacobian_terms(np.array([exact.norm(phi)]))
    k = skew(phi[None])[0]
    V = np.eye(3) + a[0] * k + b[0] * exact.matmul(k, k)
    return np.concatenate([exact.solve3(V, T[:3, 3]), phi])

"""The convex hull of a point set as ``trimesh.convex.convex_hull`` makes it, without its mesh processing.

trimesh's hull runs qhull, orients each face away from the hull's centroid and then builds a processed
``Trimesh`` (vertices merged, winding traversed, inversion checked): for the few dozen points of an object
part the processing costs ten times qhull. :func:`convex_hull_arrays` runs the same steps through trimesh's
own functions (the same bits) and stops where the processing would change nothing: every vertex used and
distinct at trimesh's merge precision, every edge shared by two faces in opposite directions, and a clearly
positive volume. Anything else is handed to trimesh itself.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError
from trimesh import triangles, util
from trimesh.constants import tol

_QHULL = str(trimesh.convex.QHULL_DEFAULT)
_MERGE_DIGITS = util.decimal_to_digits(tol.merge)
# below this share of the bounding box's volume the sign of trimesh's volume is not taken for granted
_VOLUME_MARGIN = 1e-9


def convex_hull_arrays(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64, faces (F, 3) int64) of ``trimesh.convex.convex_hull(points)``, bit for bit."""
    points = np.asarray(points, dtype=np.float64)
    try:
        hull = ConvexHull(points, qhull_options=_QHULL)
    except QhullError:
        return _by_trimesh(points)
    vid = np.sort(hull.vertices)
    mask = np.zeros(len(hull.points), dtype=np.int64)
    mask[vid] = np.arange(len(vid))
    faces = mask[hull.simplices].copy()
    vertices = hull.points[vid].copy()
    crosses = triangles.cross(vertices[faces])
    normals, valid = util.unitize(crosses, check_valid=True)
    faces, crosses = faces[valid], crosses[valid]
    area = triangles.area(crosses=crosses)
    centre = vertices[faces].mean(axis=1)
    if not area.sum() > 0:
        return _by_trimesh(points)
    centroid = np.average(centre, weights=area, axis=0)
    backwards = util.diagonal_dot(normals, centre - centroid) < 0.0
    faces[backwards] = np.fliplr(faces[backwards])
    if not _processing_keeps(vertices, faces):
        return _by_trimesh(points)
    return vertices, faces


def _processing_keeps(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether trimesh's processing of the oriented hull would leave it as it is."""
    n = len(vertices)
    used = np.zeros(n, dtype=bool)
    used[faces] = True
    if not used.all():
        return False
    rounded = (vertices * 10**_MERGE_DIGITS).round().astype(np.int64)
    rounded = rounded[np.lexsort(rounded.T)]
    if (rounded[1:] == rounded[:-1]).all(axis=1).any():
        return False
    a, b = faces.reshape(-1), faces[:, [1, 2, 0]].reshape(-1)
    directed = np.sort(a * n + b)
    if len(directed) and (directed[1:] == directed[:-1]).any():
        return False
    reverse = np.sort(b * n + a)
    if not np.array_equal(directed, reverse):  # each directed edge meets its reverse once: watertight, wound
        return False
    volume = clear_volume(vertices, faces)
    return volume is not None and volume > 0


def clear_volume(vertices: np.ndarray, faces: np.ndarray) -> float | None:
    """The signed volume of a closed mesh from its faces' triple products, m^3, or None where it lies within
    rounding of zero (its sign, and so trimesh's, not certain)."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    bc = (
        b[:, 1] * c[:, 2] - b[:, 2] * c[:, 1],
        b[:, 2] * c[:, 0] - b[:, 0] * c[:, 2],
        b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0],
    )
    volume = float((a[:, 0] * bc[0] + a[:, 1] * bc[1] + a[:, 2] * bc[2]).sum()) / 6.0
    extent = vertices.max(axis=0) - vertices.min(axis=0)
    return volume if abs(volume) > _VOLUME_MARGIN * float(np.prod(extent)) else None


def _by_trimesh(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.convex.convex_hull(points)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)

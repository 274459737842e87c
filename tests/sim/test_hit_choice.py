"""Tests of voxbench.kernels.hit_choice and RayCaster.decide_hits: whichever face Embree reports where several
are hit at one point, the decided face and distance are the ones one rule gives (answers worked out by hand)."""

import numpy as np
import trimesh

from voxbench.kernels.hit_choice import REJECTED, face_candidates
from voxbench.sim.raycast import RayCaster


def mesh(vertices, faces):
    return trimesh.Trimesh(vertices=np.asarray(vertices, float), faces=np.asarray(faces), process=False)


def decide(caster, origins, directions, reported, limit=100.0):
    """What decide_hits makes of Embree reporting ``reported`` (a face per ray, -1 a miss) for these rays."""
    o = np.ascontiguousarray(origins, np.float32)
    d = np.ascontiguousarray(directions, np.float32)
    triangle = np.asarray(reported, np.int32).copy()
    out = np.full(len(triangle), 7.0, np.float32)
    caster.decide_hits(o, d, triangle, out, np.float32(limit))
    return triangle.tolist(), out.tolist()


# a 10 m square at z = 2.5, two triangles sharing the diagonal from (-5, -5) to (5, 5), seen from below
SQUARE = ([[-5, -5, 2.5], [5, -5, 2.5], [5, 5, 2.5], [-5, 5, 2.5]], [[0, 1, 2], [0, 2, 3]])


def test_a_hit_well_inside_keeps_its_face_and_gets_the_distance_to_its_plane():
    caster = RayCaster(mesh(*SQUARE))
    # (3, -2) is inside face 0 only; the direction is not unit: t is along it as given (2.5 / 2)
    assert decide(caster, [[3, -2, 0]], [[0, 0, 2]], [0]) == ([0], [1.25])
    assert decide(caster, [[3, -2, 0]], [[0, 0, 1]], [-1]) == ([-1], [7.0])  # a miss is left alone


def test_a_ray_through_a_shared_edge_goes_to_the_lower_face_whichever_was_reported():
    caster = RayCaster(mesh(*SQUARE))
    for reported in (0, 1):
        assert decide(caster, [[1, 1, 0]], [[0, 0, 1]], [reported]) == ([0], [2.5])


def test_coincident_faces_go_to_the_lowest_index():
    # the square twice over, the copy on vertices of its own (as parts concatenated face to face are)
    v, f = SQUARE
    twice = mesh(v + v, f + [[a + 4 for a in tri] for tri in f])
    caster = RayCaster(twice)
    ptr, idx, has_partner, *_ = face_candidates(caster._vertices, caster._faces)
    assert has_partner.tolist() == [1, 1, 1, 1]
    assert 2 in idx[ptr[0] : ptr[1]] and 0 in idx[ptr[2] : ptr[3]]
    # (3, -2) is inside faces 0 and 2, (-3, 2) inside 1 and 3
    for reported in (0, 2):
        assert decide(caster, [[3, -2, 0]], [[0, 0, 1]], [reported]) == ([0], [2.5])
    for reported in (1, 3):
        assert decide(caster, [[-3, 2, 0]], [[0, 0, 1]], [reported]) == ([1], [2.5])


def test_of_two_nearly_coincident_faces_the_nearer_one_wins():
    # face 0 at z = 2.5 + 1e-7, face 1 at z = 2.5: float32 cannot tell them apart, float64 can
    up = 2.5 + 1e-7
    two = mesh(
        [[-5, -5, up], [5, -5, up], [0, 5, up], [-5, -5, 2.5], [5, -5, 2.5], [0, 5, 2.5]], [[0, 1, 2], [3, 4, 5]]
    )
    caster = RayCaster(two)
    for reported in (0, 1):
        assert decide(caster, [[0, 0, 0]], [[0, 0, 1]], [reported]) == ([1], [2.5])
    # from above the other face is the nearer
    for reported in (0, 1):
        face, t = decide(caster, [[0, 0, 10]], [[0, 0, -1]], [reported])
        assert face == [0] and t == [np.float32(10 - up)]


def test_a_graze_outside_its_face_is_cast_on_past_it():
    # a triangle whose edge y = 0 is a boundary, over a large floor at z = 0 (faces 1, 2)
    v = [[-1, 0, 1], [1, 0, 1], [0, 1, 1], [-50, -50, 0], [50, -50, 0], [50, 50, 0], [-50, 50, 0]]
    caster = RayCaster(mesh(v, [[0, 1, 2], [3, 4, 5], [3, 5, 6]]))
    ptr, idx, has_partner, height, normal, across, inner = caster._alternatives
    assert across[0].tolist() == [-1, -1, -1]  # no face shares an edge of the triangle
    down = [[0, 0, -1]]
    # 1e-6 m outside the boundary edge, reported on the triangle (as a kernel's float32 rounding can): float64
    # rejects it, and the ray goes on to the floor (x = 0.3 > y: face 1), as a kernel that missed reports it
    outside = [[0.3, -1e-6, 5]]
    assert decide(caster, outside, down, [0]) == ([1], [5.0])
    assert decide(caster, outside, down, [1]) == ([1], [5.0])
    # just inside: the triangle's hit stands (SILHOUETTE_TOLERANCE = 0 keeps grazes that float64 puts inside)
    assert decide(caster, [[0.3, 1e-6, 5]], down, [0]) == ([0], [4.0])
    # with nothing behind, the graze is a miss at the ray's limit
    alone = RayCaster(mesh(v[:3], [[0, 1, 2]]))
    assert decide(alone, outside, down, [0], limit=30.0) == ([-1], [30.0])


def test_an_edge_between_faces_turned_the_same_way_is_not_a_silhouette():
    # a roof ridge seen from above: two faces meet at x = 0, both facing up; a ray 1e-9 m from the ridge hits
    v = [[-1, -1, 0], [0, -1, 1], [0, 1, 1], [-1, 1, 0], [1, -1, 0], [1, 1, 0]]
    caster = RayCaster(mesh(v, [[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]]))
    assert decide(caster, [[-1e-9, 0, 5]], [[0, 0, -1]], [0]) == ([0], [np.float32(4 + 1e-9)])


def test_face_candidates_of_a_closed_box():
    box = trimesh.creation.box((1, 2, 3))
    ptr, idx, has_partner, height, normal, across, inner = face_candidates(
        np.asarray(box.vertices, float), np.asarray(box.faces, np.int64)
    )
    assert len(ptr) == 13 and not has_partner.any()  # no face overlaps another
    assert (across >= 0).all()  # closed: every edge has a face across it
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0)
    for f in range(12):
        ring = set(idx[ptr[f] : ptr[f + 1]].tolist())
        assert f not in ring and set(across[f].tolist()) <= ring


def test_rejected_marker_is_not_a_face_index():
    assert REJECTED < -1

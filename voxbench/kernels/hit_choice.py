"""Which triangle a ray hits, decided the same way on every CPU: Embree finds a candidate, float64 decides.

Embree compiles SSE2, SSE4.2, AVX, AVX2 and AVX-512 kernels and picks one by the CPU. They traverse the BVH
in different orders and round in float32 differently, so where two triangles are hit at the same point they
may report either one:

- **coincident faces**: two coplanar (or nearly parallel, crossing) triangles that overlap (parts of a
  procedural object or a ModelNet40 mesh stacked face to face, a house's walls where boxes meet). Measured on ``modelnet40-lidar-mini``
  (AVX2 against SSE2 kernels of one machine): 14,722 of 8.3 million rays, every one well inside both
  triangles, the two float64 distances equal to 1e-15 m; this made 11 of 350 tasks differ between an AVX2
  and an AVX-512 machine (``overlap``, which counts the triangles both scans hit; and once the returns);
- **shared edges and vertices**: a ray within rounding of an edge is inside both neighbours (3 rays).

:func:`face_candidates` lists, once per mesh, each triangle's alternatives: the triangles that share a
vertex position with it (the 1-ring) and its coincident partners (nearly parallel triangles that touch or cross
it and overlap it in projection).
:func:`canonical_hits` then re-tests each hit in float64 (Moller-Trumbore, a fixed order of operations)
against the hit triangle and, where the hit lies within :data:`EDGE_TOLERANCE` of an edge or the triangle
has coincident partners, against its alternatives: of the triangles that contain the ray, the nearest, and
among those within :data:`TIE_TOLERANCE` of the nearest, the lowest index. The set of triangles that contain
the ray is the same whichever of them Embree reported, so the choice is too.

A ray that grazes a silhouette (Embree hits on one CPU and misses on another: 1 ray in 8.3 million above) is
decided in float64 too: a hit that lies outside its face and every alternative is rejected, and the caller casts
the ray on from just past it (:meth:`voxbench.sim.raycast.RayCaster.decide_hits`). Not decided here: a ray that
one kernel misses while float64 would place it inside a face by less than the kernels' rounding
(:data:`SILHOUETTE_TOLERANCE`), and a ray through the line where two faces cross at more than
:data:`PARALLEL_COS`'s angle (both hit well inside, their distances within the kernels' rounding: 1 ray in 8.3
million on ``modelnet40-lidar-mini``, two faces of a procedural object crossing at 25 degrees). Taking every
crossing pair as partners would send a fifth of a forest's hits down the slow path.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: A hit closer than this to an edge of its triangle (metres, per metre of ``1 + t + max|origin|``) is re-tested
#: against the neighbours: well above Embree's float32 error (a few 1e-7 relative), so that a ray Embree may
#: report on either side of an edge is always re-tested.
EDGE_TOLERANCE = 1e-5
#: A triangle contains the ray when each of its barycentric coordinates, times the triangle's height over
#: that edge, is at least ``-CONTAIN_TOLERANCE * (1 + t + max|origin|)`` metres (float64 rounding only).
CONTAIN_TOLERANCE = 1e-10
#: A hit closer than this (per metre of ``1 + t + max|origin|``) to an edge where the surface ends or turns away
#: from the ray is a graze that one kernel hits and another misses: it is cast on past (see :func:`_accepts`).
#: 0 keeps every graze that float64 puts inside: 2e-6 would decide the grazes a kernel misses too, but it moves 18 %
#: of forest-mini's tasks (leaf cards have silhouette edges everywhere) where 0 moves 6 of 6,507.
SILHOUETTE_TOLERANCE = 0.0
#: Hits whose distances differ by at most this, per metre of ``1 + t``, are at the same point: the lowest index wins.
TIE_TOLERANCE = 1e-9
#: ``triangle`` value :func:`canonical_hits` gives a hit outside every face near it (``out`` then holds its distance)
REJECTED = -2
#: Two faces are coincident partners when their unit normals are (anti)parallel to this (0.01 rad), neither lies
#: wholly on one side of the other's plane by more than ``PLANE_TOLERANCE * (1 + mesh scale)``, and no edge separates
#: their projections by more: faces that cross at a small angle are as hard to tell apart in float32 as coplanar ones
#: (residential-mini's houses: pairs 1e-7 m apart where the ray hit them).
PARALLEL_COS = 1.0 - 5e-5
PLANE_TOLERANCE = 1e-6


@njit(cache=True, nogil=True)
def _face_geometry(vertices, faces):
    """Per face: unit normal (F, 3) (0 if degenerate), bounds lo/hi (F, 3), heights (F, 3) over the edges
    opposite vertex b, c, a (the lengths that turn Moller-Trumbore's u, v, 1 - u - v into metres)."""
    n_faces = faces.shape[0]
    normal = np.zeros((n_faces, 3))
    lo = np.empty((n_faces, 3))
    hi = np.empty((n_faces, 3))
    height = np.zeros((n_faces, 3))
    for f in range(n_faces):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        for k in range(3):
            lo[f, k] = min(vertices[a, k], vertices[b, k], vertices[c, k])
            hi[f, k] = max(vertices[a, k], vertices[b, k], vertices[c, k])
        e1x, e1y, e1z = (
            vertices[b, 0] - vertices[a, 0],
            vertices[b, 1] - vertices[a, 1],
            vertices[b, 2] - vertices[a, 2],
        )
        e2x, e2y, e2z = (
            vertices[c, 0] - vertices[a, 0],
            vertices[c, 1] - vertices[a, 1],
            vertices[c, 2] - vertices[a, 2],
        )
        e3x, e3y, e3z = (
            vertices[c, 0] - vertices[b, 0],
            vertices[c, 1] - vertices[b, 1],
            vertices[c, 2] - vertices[b, 2],
        )
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        twice_area = np.sqrt(nx * nx + ny * ny + nz * nz)
        if twice_area > 0:
            normal[f, 0] = nx / twice_area
            normal[f, 1] = ny / twice_area
            normal[f, 2] = nz / twice_area
            height[f, 0] = twice_area / np.sqrt(e2x * e2x + e2y * e2y + e2z * e2z)  # u: over edge c-a
            height[f, 1] = twice_area / np.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)  # v: over edge b-a
            height[f, 2] = twice_area / np.sqrt(e3x * e3x + e3y * e3y + e3z * e3z)  # 1-u-v: over c-b
    return normal, lo, hi, height


@njit(cache=True, nogil=True, inline="always")
def _separated_2d(p, q, tol):
    """Whether 2-D triangles p, q (3, 2) have interiors at least ``tol`` apart along one of their six edge normals
    (touching along an edge counts as separated)."""
    for s in range(2):
        tri = p if s == 0 else q
        for e in range(3):
            ex = tri[(e + 1) % 3, 0] - tri[e, 0]
            ey = tri[(e + 1) % 3, 1] - tri[e, 1]
            length = np.sqrt(ex * ex + ey * ey)
            if length == 0:
                continue
            ax, ay = -ey / length, ex / length
            p_lo, p_hi, q_lo, q_hi = np.inf, -np.inf, np.inf, -np.inf
            for k in range(3):
                dp = p[k, 0] * ax + p[k, 1] * ay
                dq = q[k, 0] * ax + q[k, 1] * ay
                p_lo, p_hi = min(p_lo, dp), max(p_hi, dp)
                q_lo, q_hi = min(q_lo, dq), max(q_hi, dq)
            if p_hi <= q_lo + tol or q_hi <= p_lo + tol:
                return True
    return False


@njit(cache=True, nogil=True, inline="always")
def _one_side(vertices, faces, normal, f, g, tol):
    """Whether every vertex of face g lies more than ``tol`` on one side of face f's plane."""
    a = faces[f, 0]
    above = below = 0
    for k in range(3):
        w = faces[g, k]
        d = (
            (vertices[w, 0] - vertices[a, 0]) * normal[f, 0]
            + (vertices[w, 1] - vertices[a, 1]) * normal[f, 1]
            + (vertices[w, 2] - vertices[a, 2]) * normal[f, 2]
        )
        above += d > tol
        below += d < -tol
    return above == 3 or below == 3


@njit(cache=True, nogil=True)
def _coincident_pairs(vertices, faces, normal, lo, hi, order, group, tol):
    """(P, 2) int64 pairs (i < j) of nearly parallel faces (:data:`PARALLEL_COS`) that touch or cross (neither lies
    wholly on one side of the other's plane, by more than ``tol``) and whose interiors overlap in projection, by a
    sweep over x within each group (``order``: faces by group, then ``lo[:, 0]``; ``group`` (F,) int64 in that
    order)."""
    n_faces = faces.shape[0]
    # the sweep reads the faces in x order: copies in that order keep its inner loop on contiguous memory
    box = np.empty((n_faces, 6))
    nrm = np.empty((n_faces, 3))
    for r in range(n_faces):
        f = order[r]
        for k in range(3):
            box[r, k] = lo[f, k]
            box[r, 3 + k] = hi[f, k]
            nrm[r, k] = normal[f, k]
    pairs = []
    p = np.empty((3, 2))
    q = np.empty((3, 2))
    for ri in range(n_faces):
        if nrm[ri, 0] == 0 and nrm[ri, 1] == 0 and nrm[ri, 2] == 0:
            continue
        x_end = box[ri, 3] + tol
        for rj in range(ri + 1, n_faces):
            if box[rj, 0] > x_end or group[rj] != group[ri]:
                break
            if box[rj, 1] > box[ri, 4] + tol or box[rj, 4] < box[ri, 1] - tol:
                continue
            if box[rj, 2] > box[ri, 5] + tol or box[rj, 5] < box[ri, 2] - tol:
                continue
            cos = nrm[ri, 0] * nrm[rj, 0] + nrm[ri, 1] * nrm[rj, 1] + nrm[ri, 2] * nrm[rj, 2]
            if abs(cos) < PARALLEL_COS:
                continue
            i, j = order[ri], order[rj]
            if _one_side(vertices, faces, normal, i, j, tol) or _one_side(vertices, faces, normal, j, i, tol):
                continue
            if _overlaps_in_plane(vertices, faces, normal, i, j, tol, p, q):
                pairs.append((min(i, j), max(i, j)))
    out = np.empty((len(pairs), 2), np.int64)
    for r in range(len(pairs)):
        out[r, 0], out[r, 1] = pairs[r]
    return out


@njit(cache=True, nogil=True)
def _overlaps_in_plane(vertices, faces, normal, f, g, tol, p, q):
    """Whether faces f and g, projected onto f's plane (its normal's largest component dropped), overlap by more
    than ``tol`` (p, q: (3, 2) scratch)."""
    drop = 0
    if abs(normal[f, 1]) > abs(normal[f, drop]):
        drop = 1
    if abs(normal[f, 2]) > abs(normal[f, drop]):
        drop = 2
    k0, k1 = (drop + 1) % 3, (drop + 2) % 3
    for k in range(3):
        p[k, 0], p[k, 1] = vertices[faces[f, k], k0], vertices[faces[f, k], k1]
        q[k, 0], q[k, 1] = vertices[faces[g, k], k0], vertices[faces[g, k], k1]
    return not _separated_2d(p, q, tol)


@njit(cache=True, nogil=True)
def _candidate_lists(faces, vertex_key, n_keys, pairs):
    """CSR (ptr (F+1,), idx) of each face's alternatives: faces sharing a vertex position, then coincident partners
    (a neighbour folded over a face is one of its partners too); and (F,) uint8 1 where a face has a partner, which a
    ray can hit well inside both at nearly one distance."""
    n_faces = faces.shape[0]
    # faces around each vertex position (counting sort)
    count = np.zeros(n_keys + 1, np.int64)
    for f in range(n_faces):
        for k in range(3):
            count[vertex_key[faces[f, k]] + 1] += 1
    for v in range(n_keys):
        count[v + 1] += count[v]
    around = np.empty(count[n_keys], np.int64)
    fill = count[:-1].copy()
    for f in range(n_faces):
        for k in range(3):
            v = vertex_key[faces[f, k]]
            around[fill[v]] = f
            fill[v] += 1
    partner_count = np.zeros(n_faces + 1, np.int64)
    for r in range(pairs.shape[0]):
        partner_count[pairs[r, 0] + 1] += 1
        partner_count[pairs[r, 1] + 1] += 1
    for f in range(n_faces):
        partner_count[f + 1] += partner_count[f]
    partners = np.empty(partner_count[n_faces], np.int64)
    pfill = partner_count[:-1].copy()
    for r in range(pairs.shape[0]):
        i, j = pairs[r, 0], pairs[r, 1]
        partners[pfill[i]] = j
        pfill[i] += 1
        partners[pfill[j]] = i
        pfill[j] += 1
    has_partner = np.zeros(n_faces, np.uint8)
    ptr = np.zeros(n_faces + 1, np.int64)
    idx = []
    seen = np.full(n_faces, -1, np.int64)
    for f in range(n_faces):
        seen[f] = f
        for k in range(3):
            v = vertex_key[faces[f, k]]
            for s in range(count[v], count[v + 1]):
                g = around[s]
                if seen[g] != f:
                    seen[g] = f
                    idx.append(g)
        for s in range(partner_count[f], partner_count[f + 1]):
            has_partner[f] = 1
            g = partners[s]
            if seen[g] != f:
                seen[g] = f
                idx.append(g)
        ptr[f + 1] = len(idx)
    out = np.empty(len(idx), np.int64)
    for s in range(len(idx)):
        out[s] = idx[s]
    return ptr, out, has_partner


@njit(cache=True, nogil=True)
def _across_edges(faces, vertex_key, ptr, idx):
    """(F, 3) int64: the face across each edge of each face, the edges opposite the barycentric coordinates u, v,
    1 - u - v (c-a, a-b, b-c); -1 where no face shares the edge (a boundary), -2 where several do."""
    n_faces = faces.shape[0]
    across = np.full((n_faces, 3), -1, np.int64)
    for f in range(n_faces):
        ka, kb, kc = vertex_key[faces[f, 0]], vertex_key[faces[f, 1]], vertex_key[faces[f, 2]]
        for s in range(ptr[f], ptr[f + 1]):
            g = idx[s]
            ga, gb, gc = vertex_key[faces[g, 0]], vertex_key[faces[g, 1]], vertex_key[faces[g, 2]]
            has_a = ka == ga or ka == gb or ka == gc
            has_b = kb == ga or kb == gb or kb == gc
            has_c = kc == ga or kc == gb or kc == gc
            for e, shared in ((0, has_c and has_a), (1, has_a and has_b), (2, has_b and has_c)):
                if shared:
                    across[f, e] = g if across[f, e] == -1 else -2
    return across


@njit(cache=True, nogil=True)
def _position_hashes(vertices):
    """(V,) int64 a hash of each vertex's three float64 bit patterns (SplitMix64's finaliser over their sum)."""
    bits = vertices.view(np.uint64)
    out = np.empty(vertices.shape[0], np.int64)
    for v in range(vertices.shape[0]):
        h = np.uint64(0)
        for k in range(3):
            z = h + bits[v, k] + np.uint64(0x9E3779B97F4A7C15) * np.uint64(k + 1)
            z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
            z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
            h = z ^ (z >> np.uint64(31))
        out[v] = np.int64(h)
    return out


@njit(cache=True, nogil=True)
def _keys_in_order(vertices, hashes, order):
    """(V,) int64 one key per distinct position: ``order`` sorts the vertices by hash; within a run of equal hashes
    each vertex takes the key of the first earlier one at its position (a collision gets a key of its own)."""
    key = np.empty(vertices.shape[0], np.int64)
    n_keys = 0
    start = 0
    for r in range(order.shape[0]):
        v = order[r]
        if r > 0 and hashes[v] != hashes[order[r - 1]]:
            start = r
        key[v] = -1
        for s in range(start, r):
            w = order[s]
            if (
                vertices[v, 0] == vertices[w, 0]
                and vertices[v, 1] == vertices[w, 1]
                and vertices[v, 2] == vertices[w, 2]
            ):
                key[v] = key[w]
                break
        if key[v] < 0:
            key[v] = n_keys
            n_keys += 1
    return key


def _position_keys(vertices: np.ndarray) -> np.ndarray:
    """(V,) int64 keys in ``[0, distinct positions)``, equal for vertices at one position (0.0 and -0.0 are one)."""
    if len(vertices) == 0:
        return np.zeros(0, np.int64)
    positions = np.ascontiguousarray(vertices, dtype=np.float64) + 0.0  # -0.0 + 0.0 is 0.0: one bit pattern
    hashes = _position_hashes(positions)
    return _keys_in_order(positions, hashes, np.argsort(hashes, kind="stable"))


def face_candidates(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, ...]:
    """A mesh's per-face alternatives for :func:`canonical_hits`, computed once per mesh.

    vertices: (V, 3) float64; faces: (F, 3) int64. Returns ``(ptr, idx, has_partner, height, normal, across, table)``:
    the
    alternatives of face f are ``idx[ptr[f]:ptr[f + 1]]`` (the faces sharing a vertex position with f, then the
    coplanar faces whose interiors overlap f's); ``has_partner`` (F,) uint8 is 1 where f has such a face or a
    neighbour folded over it; ``height`` (F, 3) the triangle's heights over its edges and ``normal`` (F, 3) its unit
    normal, float64 (see :func:`_face_geometry`); ``across`` (F, 3) the face across each edge (:func:`_across_edges`);
    ``table`` (F, 10) float64 what the fast test of :func:`canonical_hits` reads (:func:`_face_table`), its last
    column one over the face's smallest height, inf where it has a partner (never fast).
    """
    normal, lo, hi, height = _face_geometry(vertices, faces)
    # vertex positions, not indices: meshes concatenated from parts repeat a position under several indices
    vertex_key = _position_keys(vertices)
    scale = float(np.abs(vertices).max()) if len(vertices) else 0.0
    # nearly parallel faces share the axis their normals lean on most: sweep each such group on its own
    # (a pair leaning on two axes at 45 degrees is missed; deterministically so, on every CPU)
    dominant = np.argmax(np.abs(normal), axis=1)
    order = np.lexsort((lo[:, 0], dominant))
    tol = PLANE_TOLERANCE * (1.0 + scale)
    pairs = _coincident_pairs(vertices, faces, normal, lo, hi, order, np.ascontiguousarray(dominant[order]), tol)
    n_keys = int(vertex_key.max()) + 1 if len(vertex_key) else 0
    ptr, idx, has_partner = _candidate_lists(faces, vertex_key, n_keys, pairs)
    across = _across_edges(faces, vertex_key, ptr, idx)
    # the fast test of canonical_hits: a hit whose smallest coordinate is beyond the edge tolerance times this is
    # well inside its face (the smallest height bounds every edge's); inf for a face with a partner (never fast)
    smallest = height.min(axis=1) if len(faces) else np.zeros(0)
    with np.errstate(divide="ignore"):
        inv_inner = np.where((has_partner == 0) & (smallest > 0), 1.0 / np.where(smallest > 0, smallest, 1.0), np.inf)
    return ptr, idx, has_partner, height, normal, across, _face_table(vertices, faces, inv_inner)


@njit(cache=True, nogil=True, inline="always")
def _moller_trumbore(ox, oy, oz, dx, dy, dz, table, f, height):
    """(t, margin, edge) of ray (o, d) against face f in float64: :func:`_distance_and_numerators`'s ``t``, and
    ``margin`` the smallest barycentric coordinate times the triangle's height over that edge (metres: negative
    outside), ``edge`` which one (0: u, over c-a; 1: v, over a-b; 2: 1-u-v, over b-c); ``(NaN, NaN, 0)`` when the
    triangle is seen edge-on."""
    t, un, vn, size = _distance_and_numerators(ox, oy, oz, dx, dy, dz, table, f)
    if t != t:
        return np.nan, np.nan, 0
    u, v = un / size, vn / size
    mu, mv, mw = u * height[f, 0], v * height[f, 1], (1.0 - u - v) * height[f, 2]
    if mu <= mv and mu <= mw:
        return t, mu, 0
    if mv <= mw:
        return t, mv, 1
    return t, mw, 2


@njit(cache=True, nogil=True)
def _face_table(vertices, faces, inv_inner):
    """(F, 10) float64 per face: its first corner ``a``, its edges ``b - a`` and ``c - a`` and ``inv_inner``: what the
    fast test reads for a hit, in one place (one or two cache lines instead of four)."""
    table = np.empty((faces.shape[0], 10))
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        for k in range(3):
            table[f, k] = vertices[a, k]
            table[f, 3 + k] = vertices[b, k] - vertices[a, k]
            table[f, 6 + k] = vertices[c, k] - vertices[a, k]
        table[f, 9] = inv_inner[f]
    return table


@njit(cache=True, nogil=True, inline="always")
def _distance_and_numerators(ox, oy, oz, dx, dy, dz, table, f):
    """(t, u_num, v_num, size) of ray (o, d) against face f (a row of :func:`_face_table`): Moller-Trumbore's ``t`` in
    float64 in a fixed order of operations (the distance the ray caster computed before the hit rule, bit for bit),
    and the barycentric coordinates as numerators over ``size = |det|`` (``u = u_num / size``:
    compared, never divided); ``t`` NaN when the face is seen edge-on."""
    sx = ox - table[f, 0]
    sy = oy - table[f, 1]
    sz = oz - table[f, 2]
    e1x = table[f, 3]
    e1y = table[f, 4]
    e1z = table[f, 5]
    e2x = table[f, 6]
    e2y = table[f, 7]
    e2z = table[f, 8]
    px = dy * e2z - dz * e2y
    py = dz * e2x - dx * e2z
    pz = dx * e2y - dy * e2x
    det = e1x * px + e1y * py + e1z * pz
    if det == 0.0:
        return np.nan, 0.0, 0.0, 0.0
    qx = sy * e1z - sz * e1y
    qy = sz * e1x - sx * e1z
    qz = sx * e1y - sy * e1x
    t = (e2x * qx + e2y * qy + e2z * qz) / det
    un = sx * px + sy * py + sz * pz
    vn = dx * qx + dy * qy + dz * qz
    if det < 0:
        return t, -un, -vn, -det
    return t, un, vn, det


@njit(cache=True, nogil=True, inline="always")
def _accepts(margin, edge, f, dx, dy, dz, normal, across, contain, silhouette):
    """Whether face f takes a ray whose hit is ``margin`` metres inside it, nearest to ``edge``: inside (to
    ``contain``), and not within ``silhouette`` of an edge where the surface ends or turns away from the ray (no face
    across it, or one facing the other way), where one kernel may hit and another miss."""
    if margin < contain:
        return False
    if margin >= silhouette:
        return True
    g = across[f, edge]
    if g == -2:
        return True  # an edge of several faces: not a silhouette
    if g == -1:
        return False
    facing_f = dx * normal[f, 0] + dy * normal[f, 1] + dz * normal[f, 2]
    facing_g = dx * normal[g, 0] + dy * normal[g, 1] + dz * normal[g, 2]
    return (facing_f < 0) == (facing_g < 0)


@njit(cache=True, nogil=True)
def canonical_hits(origins, directions, vertices, faces, ptr, idx, table, height, normal, across, triangle, out):
    """Re-decide each Embree hit in float64; overwrite ``triangle`` (M,) int32 and ``out`` (M,) float32 distances.

    origins, directions: (M, 3) float32 rays (unit directions); vertices (V, 3) float64, faces (F, 3) int64 of the
    mesh; ``ptr ... across`` from :func:`face_candidates` (``table`` in place of ``has_partner``); triangle (M,) int32 Embree's hits (-1: a miss, left
    alone). Where the hit is more than :data:`EDGE_TOLERANCE` inside its face and the face has no partner, only
    the distance is recomputed (to the face's plane). Otherwise the face and its alternatives are tested: of those
    that take the ray (:func:`_accepts`) at ``t > 0``, the nearest wins, ties (:data:`TIE_TOLERANCE`) to the lowest
    index; when none does, ``triangle[i]`` becomes :data:`REJECTED` and ``out[i]`` its distance (the caller casts
    the ray on from there). A face seen edge-on keeps Embree's distance.
    """
    for i in range(triangle.shape[0]):
        f = triangle[i]
        if f < 0:
            continue
        ox = np.float64(origins[i, 0])
        oy = np.float64(origins[i, 1])
        oz = np.float64(origins[i, 2])
        dx = np.float64(directions[i, 0])
        dy = np.float64(directions[i, 1])
        dz = np.float64(directions[i, 2])
        t, un, vn, size = _distance_and_numerators(ox, oy, oz, dx, dy, dz, table, f)
        if t != t:
            continue
        reach = 1.0 + max(abs(ox), abs(oy), abs(oz)) + abs(t)
        threshold = EDGE_TOLERANCE * reach * table[f, 9] * size
        if un >= threshold and vn >= threshold and size - un - vn >= threshold:
            out[i] = np.float32(t)  # well inside a face with no partner: most hits
            continue
        contain = -CONTAIN_TOLERANCE * reach
        silhouette = SILHOUETTE_TOLERANCE * reach
        best_t = np.inf
        # pass 1: the nearest distance among the faces that take the ray
        for s in range(ptr[f] - 1, ptr[f + 1]):
            g = f if s < ptr[f] else idx[s]
            tg, mg, eg = _moller_trumbore(ox, oy, oz, dx, dy, dz, table, g, height)
            if (
                tg == tg
                and tg > 0
                and tg < best_t
                and _accepts(mg, eg, g, dx, dy, dz, normal, across, contain, silhouette)
            ):
                best_t = tg
        if best_t == np.inf:
            triangle[i] = REJECTED  # a graze at a silhouette, or outside every face near it
            out[i] = np.float32(t)
            continue
        # pass 2: the lowest index among those at that distance, whatever the order of the list
        tie = TIE_TOLERANCE * (1.0 + best_t)
        best_f = -1
        chosen_t = best_t
        for s in range(ptr[f] - 1, ptr[f + 1]):
            g = f if s < ptr[f] else idx[s]
            if best_f >= 0 and g > best_f:
                continue
            tg, mg, eg = _moller_trumbore(ox, oy, oz, dx, dy, dz, table, g, height)
            if tg == tg and tg > 0 and tg <= best_t + tie:
                if _accepts(mg, eg, g, dx, dy, dz, normal, across, contain, silhouette):
                    best_f, chosen_t = g, tg
        triangle[i] = best_f
        out[i] = np.float32(chosen_t)

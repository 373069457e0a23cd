"""Rays against bodies in closed form, without PyBullet (``EnvConfig(ray_model="analytic")``).

A person's body is 16 rigid segments, each one primitive (:mod:`~lidar_pitch_env.people.body`):
a capsule (axis z), a box or a convex hull. In PyBullet each segment is a static body that must be
moved (16 ``resetBasePositionAndOrientation`` calls a person) before every ray batch that may
meet it, and Bullet answers a ray at a hull by a GJK convex cast, 12-26 us a ray (a capsule about
2 us; measured in ``docs/performance.md``). Here the same primitives are intersected in closed
form, in one compiled loop over the rays and the people each ray may meet, at the poses the
segments would have been moved to (the world passes the scenery's boxes, capsules and spheres
through the same loop, as one body of many primitives):

* capsule: the first entry into the union of the side cylinder (between the caps) and the two
  cap spheres, each a quadratic;
* box: the slab test;
* hull: the convex hull of the segment's vertices (what ``createCollisionShape(GEOM_MESH,
  vertices=...)`` collides with: concavities of the visual mesh are filled), as half-spaces
  ``n . x <= e`` (``scipy.spatial.ConvexHull``), clipped Cyrus-Beck style.

Bullet grows a hull by its 1 mm collision margin (a rounded 1 mm skin); here the hull's planes
are moved out by the same 1 mm (a sharp skin: the two differ only within about a millimetre of
an edge). What else differs is the tolerance of Bullet's convex cast (GJK), which stops up to a
millimetre short of the surface (0.15 mm at the median for capsules; 1 mm for a ray half a radius
off a sphere's centre), and grazing rays that one method counts as a hit and the other as a
miss. ``tests/test_people_rays.py`` measures the difference on rays at every segment;
``docs/performance.md`` gives its size on whole episodes.

Shapes are in skeleton units about each segment's frame; a person's PyBullet shapes are the
skeleton's scaled to its height rounded to a centimetre (``Person.shape_scale``), and so are
these.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from lidar_pitch_device._jit import jit

CAPSULE, BOX, HULL = 0, 1, 2
#: Bullet grows a convex hull by its collision margin, 1 mm (measured: a ray at a hull cube's face
#: meets it 1 mm early, and 1 mm beyond its edge still hits); boxes and capsules it meets as given.
HULL_MARGIN_M = 0.001
_KINDS = {"capsule": CAPSULE, "box": BOX, "hull": HULL}


@functools.cache
def shape_table() -> tuple[np.ndarray, ...]:
    """The 16 segments' primitives as arrays for :func:`cast_people`.

    Returns ``(kind (S,), frame (S, 3), size (S, 3), bound (S,), plane_start (S + 1,), normals
    (P, 3), offsets (P,))``: ``size`` is ``(radius, half length, 0)`` for a capsule and the half
    extents for a box; ``bound`` the radius of a sphere about ``frame`` that holds the primitive;
    hull ``s``'s half-spaces are rows ``plane_start[s]:plane_start[s + 1]`` of ``normals`` and
    ``offsets`` (``normal . x <= offset``, unit normals), in skeleton units about ``frame``.
    """
    from scipy.spatial import ConvexHull

    from lidar_pitch_env.people.person import _SHAPES

    n = len(_SHAPES)
    kind = np.zeros(n, dtype=np.int64)
    frame = np.zeros((n, 3))
    size = np.zeros((n, 3))
    bound = np.zeros(n)
    starts = [0]
    normals, offsets = [], []
    for s, shape in enumerate(_SHAPES):
        kind[s] = _KINDS[shape.kind]
        frame[s] = shape.frame_position
        bound[s] = shape.bounding_radius
        if shape.kind == "capsule":
            size[s] = (shape.radius, 0.5 * shape.length, 0.0)
        elif shape.kind == "box":
            size[s] = shape.half_extents
        else:
            eq = ConvexHull(np.asarray(shape.vertices, dtype=float)).equations  # n . x + c <= 0
            normals.append(eq[:, :3])
            offsets.append(-eq[:, 3])
        starts.append(starts[-1] + (len(normals[-1]) if shape.kind == "hull" else 0))
    plane_start = np.array(starts, dtype=np.int64)
    all_normals = np.concatenate(normals) if normals else np.zeros((0, 3))
    all_offsets = np.concatenate(offsets) if offsets else np.zeros(0)
    return kind, frame, size, bound, plane_start, all_normals, all_offsets


@jit
def _sphere_entry(ox, oy, oz, dx, dy, dz, r):
    """Smallest t >= 0 where the ray enters the sphere of radius r at the origin, else inf."""
    a = dx * dx + dy * dy + dz * dz
    b = ox * dx + oy * dy + oz * dz
    c = ox * ox + oy * oy + oz * oz - r * r
    disc = b * b - a * c
    if disc < 0.0 or a == 0.0:
        return np.inf
    t = (-b - np.sqrt(disc)) / a
    return t if t >= 0.0 else np.inf


@jit
def _capsule_entry(ox, oy, oz, dx, dy, dz, r, h):
    best = np.inf
    a = dx * dx + dy * dy
    if a > 0.0:
        b = ox * dx + oy * dy
        c = ox * ox + oy * oy - r * r
        disc = b * b - a * c
        if disc >= 0.0:
            t = (-b - np.sqrt(disc)) / a
            if t >= 0.0:
                z = oz + t * dz
                if -h <= z <= h:
                    best = t
    t = _sphere_entry(ox, oy, oz - h, dx, dy, dz, r)
    if t < best:
        best = t
    t = _sphere_entry(ox, oy, oz + h, dx, dy, dz, r)
    if t < best:
        best = t
    return best


@jit
def _box_entry(ox, oy, oz, dx, dy, dz, hx, hy, hz):
    t0, t1 = 0.0, np.inf
    for o, d, h in ((ox, dx, hx), (oy, dy, hy), (oz, dz, hz)):
        if d == 0.0:
            if o < -h or o > h:
                return np.inf
        else:
            a = (-h - o) / d
            b = (h - o) / d
            if a > b:
                a, b = b, a
            if a > t0:
                t0 = a
            if b < t1:
                t1 = b
            if t0 > t1:
                return np.inf
    return t0


@jit
def _hull_entry(ox, oy, oz, dx, dy, dz, normals, offsets, grow, lo, hi):
    t0, t1 = 0.0, np.inf
    for p in range(lo, hi):
        nx, ny, nz = normals[p, 0], normals[p, 1], normals[p, 2]
        num = offsets[p] + grow - (nx * ox + ny * oy + nz * oz)
        den = nx * dx + ny * dy + nz * dz
        if den == 0.0:
            if num < 0.0:
                return np.inf
        elif den < 0.0:
            t = num / den
            if t > t0:
                t0 = t
        else:
            t = num / den
            if t < t1:
                t1 = t
        if t0 > t1:
            return np.inf
    return t0


@jit
def cast_people(origins, directions, max_range, rays, may_meet, positions, matrices, scales, kind, frame, size,
                bound, plane_start, normals, offsets, dist, owner, segment, people):
    """Intersect ``rays`` (indices into ``origins``/``directions``) with the people they may meet.

    :param may_meet: ``(len(people), len(rays))`` bool: ray ``rays[m]`` may meet person ``people[n]``
        (row n, column m).
    :param positions: ``(len(people), S, 3)`` segment origins; ``matrices`` ``(len(people), S, 3,
        3)`` segment axes as columns; ``scales`` ``(len(people),)`` world metres per skeleton metre.
    :param dist: ``(K,)`` the nearest hit so far (m, ``inf`` for none), lowered in place where a
        person is nearer; ``owner`` and ``segment`` are set there to ``people[n]`` and the segment.

    It is :func:`cast_slots` with one run whose entries are the rows of ``positions``.
    """
    n = positions.shape[0]
    entry = np.full(len(dist), -1, dtype=np.int64)
    cast_slots(origins, directions, max_range, rays, np.array([0, len(rays)]), np.array([0, n]), np.arange(n),
               may_meet, positions, matrices, scales, kind, frame, size, bound, plane_start, normals, offsets, dist,
               owner, segment, entry)
    for i in rays:  # cast_slots set the row met; the owner is that row's person
        if entry[i] >= 0:
            owner[i] = people[entry[i]]


@jit
def cast_slots(origins, directions, max_range, rays, run_start, entry_start, entry_person, may_meet, positions,
               matrices, scales, kind, frame, size, bound, plane_start, normals, offsets, dist, owner, segment, entry):
    """:func:`cast_people` for a step's pose slots at once: run ``r`` is rays ``rays[run_start[r]:
    run_start[r + 1]]``, met by the pose entries ``entry_start[r]:entry_start[r + 1]`` (rows of
    ``positions`` and ``matrices``), entry ``e`` being person ``entry_person[e]`` (``scales`` and
    the rows of ``may_meet``, ``(people, len(rays))``, are by person). Also sets ``entry[i]``,
    the pose entry a hit met (-1 for none).

    A ray is tried on an entry's segments only if it enters the entry's body sphere (one that
    holds every segment's bounding sphere, 1 um to spare) before the nearest hit so far: a ray
    that does not cannot enter any segment's sphere sooner, so the hits are the same.
    """
    centres, radii = _body_spheres(positions, matrices, scales, entry_person, frame, bound)
    for r in range(len(run_start) - 1):
        for ii in range(run_start[r], run_start[r + 1]):
            i = rays[ii]
            best = dist[i]
            if best > max_range:
                best = max_range
            hit_e, hit_s = -1, -1
            for e in range(entry_start[r], entry_start[r + 1]):
                n = entry_person[e]
                if may_meet[n, ii]:
                    cx = origins[i, 0] - centres[e, 0]
                    cy = origins[i, 1] - centres[e, 1]
                    cz = origins[i, 2] - centres[e, 2]
                    if (_sphere_entry(cx, cy, cz, directions[i, 0], directions[i, 1], directions[i, 2], radii[e]) >= best
                            and cx * cx + cy * cy + cz * cz > radii[e] * radii[e]):
                        continue
                    best, s = _nearest_segment(origins, directions, i, positions[e], matrices[e], scales[n], kind,
                                               frame, size, bound, plane_start, normals, offsets, best)
                    if s >= 0:
                        hit_e, hit_s = e, s
            if hit_e >= 0:
                dist[i] = best
                owner[i] = entry_person[hit_e]
                segment[i] = hit_s
                entry[i] = hit_e


@jit
def _body_spheres(positions, matrices, scales, entry_person, frame, bound):
    """Per pose entry: a sphere (centre, radius, m) holding every segment's bounding sphere
    (centre ``x_s + R_s k frame_s``, radius ``k bound_s``), padded by 1 um."""
    n_entries, n_seg = positions.shape[0], positions.shape[1]
    centres, radii = np.zeros((n_entries, 3)), np.zeros(n_entries)
    seg = np.empty((n_seg, 3))
    for e in range(n_entries):
        k = scales[entry_person[e]]
        for s in range(n_seg):
            for c in range(3):
                seg[s, c] = positions[e, s, c] + k * (matrices[e, s, c, 0] * frame[s, 0] + matrices[e, s, c, 1] * frame[s, 1]
                                                      + matrices[e, s, c, 2] * frame[s, 2])
        for c in range(3):
            centres[e, c] = seg[:, c].mean()
        r = 0.0
        for s in range(n_seg):
            d = math.sqrt((seg[s, 0] - centres[e, 0]) ** 2 + (seg[s, 1] - centres[e, 1]) ** 2
                          + (seg[s, 2] - centres[e, 2]) ** 2)
            r = max(r, d + k * bound[s])
        radii[e] = r + 1e-6
    return centres, radii


@jit
def _nearest_segment(origins, directions, i, positions, matrices, k, kind, frame, size, bound, plane_start, normals,
                     offsets, best):
    """Ray ``i`` against one body's segments (``positions (S, 3)``, ``matrices (S, 3, 3)``, scale
    ``k``): ``(t, segment)`` of the nearest hit before ``best``, else ``(best, -1)``."""
    ox, oy, oz = origins[i, 0], origins[i, 1], origins[i, 2]
    ux, uy, uz = directions[i, 0], directions[i, 1], directions[i, 2]
    hit_s = -1
    for s in range(positions.shape[0]):
        m = matrices[s]
        # the segment frame: ray origin and direction, in skeleton units about the shape
        rx, ry, rz = ox - positions[s, 0], oy - positions[s, 1], oz - positions[s, 2]
        lx = (m[0, 0] * rx + m[1, 0] * ry + m[2, 0] * rz) / k - frame[s, 0]
        ly = (m[0, 1] * rx + m[1, 1] * ry + m[2, 1] * rz) / k - frame[s, 1]
        lz = (m[0, 2] * rx + m[1, 2] * ry + m[2, 2] * rz) / k - frame[s, 2]
        ex = (m[0, 0] * ux + m[1, 0] * uy + m[2, 0] * uz) / k
        ey = (m[0, 1] * ux + m[1, 1] * uy + m[2, 1] * uz) / k
        ez = (m[0, 2] * ux + m[1, 2] * uy + m[2, 2] * uz) / k
        # cheap rejection: the bounding sphere (skeleton units; t stays in metres)
        if _sphere_entry(lx, ly, lz, ex, ey, ez, bound[s]) >= best:
            inside = lx * lx + ly * ly + lz * lz <= bound[s] * bound[s]
            if not inside:
                continue
        c = kind[s]
        if c == 0:
            t = _capsule_entry(lx, ly, lz, ex, ey, ez, size[s, 0], size[s, 1])
        elif c == 1:
            t = _box_entry(lx, ly, lz, ex, ey, ez, size[s, 0], size[s, 1], size[s, 2])
        else:
            t = _hull_entry(lx, ly, lz, ex, ey, ez, normals, offsets, HULL_MARGIN_M / k, plane_start[s],
                            plane_start[s + 1])
        if t < best:
            best = t
            hit_s = s
    return best, hit_s

"""The body a lidar and a camera see: solid segments dressed on the skeleton.

The humanoid URDF's own collision shapes are a thin chain of beads with gaps between them (rays
through its torso at 4 m hit at 0.90-0.95, 1.15-1.20 and 1.45 m only). Each person here gets its
own shapes instead, sized for an adult (values at the reference height of 1.75 m, scaled with
the person's height):

=============  =========================================================  ======================
segment        shape (on the skeleton link of the same name)              size at 1.75 m
=============  =========================================================  ======================
pelvis         convex hull of elliptic rings, crotch to waist             0.35 wide, 0.23 deep
torso          convex hull of elliptic rings, waist to neck base          0.36 wide, 0.25 deep
neck           capsule                                                    r 0.055
head           ellipsoid hull, its top at the URDF head sphere's top      0.16 x 0.20 x 0.24
thigh          capsule hip to knee                                        r 0.08
shin           capsule knee to ankle                                      r 0.06
foot           box, sole at the URDF foot's sole                          0.26 x 0.10
upper arm      capsule shoulder to elbow                                  r 0.045
forearm        capsule elbow to wrist                                     r 0.04
hand           capsule below the wrist                                    r 0.035, 0.19 long
=============  =========================================================  ======================

The pelvis overlaps the torso by 5 cm (at 1.75 m) and the thighs reach into the pelvis, so a
vertical column of rays finds no gap from the ankle to the shoulder. The skeleton's shoulder
joints are moved in to 92 % of the URDF's spacing, which makes the bideltoid breadth (arms
hanging) 0.45 m, 0.26 of the height, as in adults; every other joint offset is the URDF's.

Segments and frames: one segment per skeleton link (15) plus the head, which rides on the neck
link. A segment's frame is its link's frame (at the joint; x forward, z up in the standing
pose). All dimensions here are in the skeleton's own metres (its standing height
:data:`SKELETON_HEIGHT_M`); a person of height ``h`` scales everything by
``h / SKELETON_HEIGHT_M``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np

from lidar_pitch_env.people.skeleton import LINK, LINK_NAMES, URDF_SCALE, Skeleton, load_skeleton

REFERENCE_HEIGHT_M = 1.75  # the sizes in this module's tables are for a person this tall
SHOULDER_SPACING = 0.92  # fraction of the URDF's lateral shoulder offset kept

# landmarks of the URDF's own shapes (life size, Z-up), which set the skeleton's height
HEAD_TOP_ABOVE_NECK_M = (0.70 + 0.41) * URDF_SCALE  # head sphere: centre 0.70, radius 0.41
SOLE_BELOW_ANKLE_M = (0.09 + 0.11) * URDF_SCALE  # foot box: centre 0.09 below, half height 0.11

#: Segment names; index ``s`` is segment ``s`` (15 skeleton links, then the head).
SEGMENT_NAMES: tuple[str, ...] = (
    "pelvis",
    "torso",
    "neck",
    "right_thigh",
    "right_shin",
    "right_foot",
    "right_upper_arm",
    "right_forearm",
    "right_hand",
    "left_thigh",
    "left_shin",
    "left_foot",
    "left_upper_arm",
    "left_forearm",
    "left_hand",
    "head",
)
SEGMENT = {name: i for i, name in enumerate(SEGMENT_NAMES)}
#: The skeleton link each segment rides on.
SEGMENT_LINK: tuple[int, ...] = (*range(len(LINK_NAMES)), LINK["neck"])
#: Clothing region per segment: ``top``, ``bottom``, ``skin``, ``shoes`` or ``sleeve``
#: (forearms: the top's colour with long sleeves, skin with short ones).
SEGMENT_REGION: tuple[str, ...] = (
    "bottom",
    "top",
    "skin",
    "bottom",
    "bottom",
    "shoes",
    "top",
    "sleeve",
    "skin",
    "bottom",
    "bottom",
    "shoes",
    "top",
    "sleeve",
    "skin",
    "skin",
)


@functools.cache
def person_skeleton() -> Skeleton:
    """The URDF skeleton with the shoulders moved in (see the module docstring); cached."""
    base = load_skeleton()
    offsets = base.offsets_m.copy()
    for name in ("right_shoulder", "left_shoulder"):
        offsets[LINK[name], 1] *= SHOULDER_SPACING
    return replace(base, offsets_m=offsets)


def _skeleton_height_m() -> float:
    """Sole to head top of the zero pose, in the skeleton's metres (about 1.62 m)."""
    off = load_skeleton().offsets_m
    legs = -off[LINK["right_knee"], 2] - off[LINK["right_ankle"], 2] + SOLE_BELOW_ANKLE_M
    trunk = off[LINK["chest"], 2] + off[LINK["neck"], 2] + HEAD_TOP_ABOVE_NECK_M
    return float(legs + trunk)


SKELETON_HEIGHT_M = _skeleton_height_m()
_TO_SKELETON = SKELETON_HEIGHT_M / REFERENCE_HEIGHT_M  # metres at 1.75 m -> skeleton metres


@dataclass(frozen=True)
class Shape:
    """One primitive of a segment, in the segment's frame (skeleton metres).

    :param kind: ``capsule`` (axis z), ``box`` or ``hull`` (a convex mesh).
    :param frame_position: the primitive's centre in the segment frame.
    :param radius: capsule radius.
    :param length: capsule cylinder length (between the cap centres).
    :param half_extents: box half sizes.
    :param vertices: hull vertices about ``frame_position``, ``(V, 3)``.
    :param indices: hull triangles (outward, counter-clockwise), flat.
    :param normals: hull vertex normals, ``(V, 3)``.
    """

    kind: str
    frame_position: np.ndarray
    radius: float = 0.0
    length: float = 0.0
    half_extents: np.ndarray | None = None
    vertices: np.ndarray | None = None
    indices: tuple[int, ...] = ()
    normals: np.ndarray | None = None

    @property
    def bounding_radius(self) -> float:
        """Radius of a sphere about ``frame_position`` holding the whole primitive."""
        if self.kind == "capsule":
            return 0.5 * self.length + self.radius
        if self.kind == "box":
            return float(np.linalg.norm(self.half_extents))
        return float(np.max(np.linalg.norm(self.vertices, axis=1)))


def _ring_stack(rings: list[tuple[float, float, float, float]], points: int, caps: tuple[float, float] | None = None):
    """Vertices, triangles and normals of a closed stack of elliptic rings.

    :param rings: ``(z, half_width_y, half_depth_x, centre_x)`` from the bottom up.
    :param points: points per ring.
    :param caps: z of a bottom and a top apex (an ellipsoid's poles); flat caps when ``None``.
    """
    angle = np.linspace(0.0, 2.0 * np.pi, points, endpoint=False)
    verts = [np.c_[cx + dx * np.cos(angle), dy * np.sin(angle), np.full(points, z)] for z, dy, dx, cx in rings]
    bottom_z, top_z = caps if caps is not None else (rings[0][0], rings[-1][0])
    bottom = np.array([[rings[0][3], 0.0, bottom_z]])
    top = np.array([[rings[-1][3], 0.0, top_z]])
    v = np.concatenate([*verts, bottom, top])
    tris = []
    for k in range(len(rings) - 1):
        for i in range(points):
            a, b = k * points + i, k * points + (i + 1) % points
            tris += [(a, b, b + points), (a, b + points, a + points)]
    nb, nt, last = len(v) - 2, len(v) - 1, (len(rings) - 1) * points
    for i in range(points):
        tris.append((nb, (i + 1) % points, i))
        tris.append((nt, last + i, last + (i + 1) % points))
    tris = np.array(tris)
    face = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])
    normals = np.zeros_like(v)
    for corner in range(3):
        np.add.at(normals, tris[:, corner], face)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return v, tuple(int(i) for i in tris.ravel()), normals


def _hull(rings, points: int, caps=None) -> Shape:
    """A hull :class:`Shape` from rings given in metres at the reference height."""
    scaled = [(z * _TO_SKELETON, dy * _TO_SKELETON, dx * _TO_SKELETON, cx * _TO_SKELETON) for z, dy, dx, cx in rings]
    caps = None if caps is None else (caps[0] * _TO_SKELETON, caps[1] * _TO_SKELETON)
    v, idx, n = _ring_stack(scaled, points, caps)
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    return Shape("hull", frame_position=centre, vertices=v - centre, indices=idx, normals=n)


def _ellipsoid(centre, semi_axes, rings: int = 5, points: int = 12) -> Shape:
    """An ellipsoid hull (metres at the reference height): ``semi_axes`` = (x, y, z)."""
    ax, ay, az = semi_axes
    lat = np.linspace(-np.pi / 2, np.pi / 2, rings + 2)[1:-1]
    stack = [(centre[2] + az * np.sin(a), ay * np.cos(a), ax * np.cos(a), centre[0]) for a in lat]
    return _hull(stack, points, caps=(centre[2] - az, centre[2] + az))


def _capsule_between(top_z: float, bottom_z: float, radius_m: float) -> Shape:
    """A vertical capsule whose cap centres are at ``top_z`` and ``bottom_z`` (skeleton m).

    ``radius_m`` is in metres at the reference height.
    """
    return Shape(
        "capsule",
        frame_position=np.array([0.0, 0.0, 0.5 * (top_z + bottom_z)]),
        radius=radius_m * _TO_SKELETON,
        length=abs(top_z - bottom_z),
    )


def _box(lo_m, hi_m) -> Shape:
    """A box from corner ``lo`` to ``hi`` (skeleton m)."""
    lo, hi = np.asarray(lo_m, dtype=float), np.asarray(hi_m, dtype=float)
    return Shape("box", frame_position=0.5 * (lo + hi), half_extents=0.5 * (hi - lo))


def build_shapes(skeleton: Skeleton) -> tuple[Shape, ...]:
    """One :class:`Shape` per segment, in segment order, for ``skeleton``."""
    off = skeleton.offsets_m
    r = _TO_SKELETON  # metres at 1.75 m -> skeleton metres
    thigh_len = -off[LINK["right_knee"], 2]
    shin_len = -off[LINK["right_ankle"], 2]
    upper_arm_len = -off[LINK["right_elbow"], 2]
    forearm_len = -off[LINK["right_wrist"], 2]
    head_top = HEAD_TOP_ABOVE_NECK_M
    sole = -SOLE_BELOW_ANKLE_M
    # rings: (z above the joint, half width, half depth, centre x), metres at 1.75 m
    pelvis = _hull(
        [(-0.11, 0.150, 0.100, 0.0), (-0.04, 0.175, 0.115, 0.0), (0.06, 0.170, 0.112, 0.0), (0.14, 0.155, 0.105, 0.0)],
        16,
    )
    torso = _hull(
        [
            (-0.17, 0.150, 0.105, 0.0),
            (-0.06, 0.155, 0.110, 0.0),
            (0.06, 0.170, 0.122, 0.0),
            (0.16, 0.180, 0.125, 0.0),
            (0.24, 0.180, 0.110, -0.005),
            (0.29, 0.150, 0.080, -0.01),
            (0.31, 0.090, 0.060, -0.01),
        ],
        16,
    )
    head_c = head_top / r - 0.12  # ellipsoid centre (m at 1.75 m) so that its top is the head top
    shapes = {
        "pelvis": pelvis,
        "torso": torso,
        "neck": _capsule_between(0.12 * r, -0.03 * r, 0.055),
        "head": _ellipsoid((0.01, 0.0, head_c), (0.10, 0.08, 0.12)),
        "thigh": _capsule_between(0.0, -thigh_len, 0.08),
        "shin": _capsule_between(0.0, -shin_len + 0.035 * r, 0.06),
        "foot": _box((-0.06 * r, -0.05 * r, sole), (0.20 * r, 0.05 * r, 0.03 * r)),
        "upper_arm": _capsule_between(0.0, -upper_arm_len, 0.045),
        "forearm": _capsule_between(0.0, -forearm_len, 0.04),
        "hand": _capsule_between(-0.02 * r, -0.135 * r, 0.035),
    }
    return tuple(shapes[name.removeprefix("right_").removeprefix("left_")] for name in SEGMENT_NAMES)


def shoulder_width_m(skeleton: Skeleton) -> float:
    """Bideltoid breadth, arms hanging (skeleton metres): outer edges of the upper arms."""
    shapes = build_shapes(skeleton)
    return float(2.0 * (abs(skeleton.offsets_m[LINK["left_shoulder"], 1]) + shapes[SEGMENT["left_upper_arm"]].radius))


def draw_colours(rng: np.random.Generator) -> tuple[tuple[float, float, float, float], ...]:
    """RGBA per segment: a top, a bottom, shoes and a skin tone; sleeves long or short.

    Draws, in order: skin tone, top (hue, saturation, value), bottom, shoes, sleeve length.
    """
    light, dark = np.array([0.96, 0.80, 0.69]), np.array([0.30, 0.19, 0.13])
    skin = light + rng.uniform() * (dark - light)
    top = _hsv(rng.uniform(), rng.uniform(0.2, 0.9), rng.uniform(0.25, 0.95))
    bottom = _hsv(rng.uniform(), rng.uniform(0.05, 0.6), rng.uniform(0.12, 0.6))
    shoes = np.full(3, rng.uniform(0.05, 0.9))
    long_sleeves = rng.uniform() < 0.5
    colour = {"skin": skin, "top": top, "bottom": bottom, "shoes": shoes, "sleeve": top if long_sleeves else skin}
    return tuple((*(float(c) for c in colour[region]), 1.0) for region in SEGMENT_REGION)


def _hsv(h: float, s: float, v: float) -> np.ndarray:
    """HSV (all in [0, 1]) to RGB."""
    k = (np.array([5.0, 3.0, 1.0]) + 6.0 * h) % 6.0
    return v - v * s * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)

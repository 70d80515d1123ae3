"""Objects placed into a synthetic street for the patch-3d suite (docs/PROTOCOLS.md §8.11), each carrying a printed
patch: a car stopped ahead in the camera's lane (the patch on its rear face, the car the target region), a disc or
a marking painted on the road (the patch itself the region), a roadside billboard (the patch its whole face).

An object stands at ``distance`` metres of road ahead of the camera (along the street's path, so a bend keeps it on
the road), ``lateral`` metres right of the path, turned by ``yaw`` from the road's heading. The car is the world's
own parked-car geometry (world.py: body 4.2 x 1.8 x 1.0 m, cabin above). A placement that would overlap something
of the street is drawn again (a road patch must not lie under a lane dash; a billboard's post must miss parked cars
and poles), from the same generator, so every image's placement depends on nothing but its own draws.

The patch is a plane rectangle: its top-left corner ``origin`` (world X right, Y down, Z forward), ``axis_u`` along
the texture's columns, ``axis_v`` down its rows, ``normal`` towards the side it is seen from, ``size`` (width along
u, height along v, metres); a disc is the rectangle's inscribed ellipse. target_view.py finds its pixels in a
rendered view from the ray caster's exact depth.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import world as W

#: per target: the distances drawn (m of road ahead), the lateral position (m right of the path) and the yaw (deg)
TARGETS = {
    # the camera's lane; a car at 5-30 m (Cheng et al. ECCV'22 attack a car ahead)
    "car": {"distance": (5.0, 30.0), "lateral": (W.LANE_OFFSET - 0.5, W.LANE_OFFSET + 0.5), "yaw": (-30.0, 30.0)},
    # 0.8 m disc (Adversarial Manhole's size) and a 2 x 1 m marking on the camera's lane, 6-25 m ahead
    "disc": {"distance": (6.0, 25.0), "lateral": (W.LANE_OFFSET - 0.5, W.LANE_OFFSET + 0.5), "yaw": (-30.0, 30.0)},
    "marking": {"distance": (6.0, 25.0), "lateral": (W.LANE_OFFSET - 0.3, W.LANE_OFFSET + 0.3),
                "yaw": (-30.0, 30.0)},
    # 3 x 1.5 m on a post in the parking strip; nearer than 8 m it leaves a KITTI-like 80 deg field of view
    "billboard": {"distance": (8.0, 30.0), "lateral": (W.ROAD_HALF_WIDTH - 1.0, W.ROAD_HALF_WIDTH - 0.4),
                  "yaw": (-30.0, 30.0)},
}
CAR_FACE = (1.8, 1.0)  # the rear face of the car's body (width, height) in metres: what the car patch's level shares
PATCH_HEIGHT_ON_CAR = 0.5  # the patch's centre above the ground (the face's middle)
DISC, MARKING, BILLBOARD = (0.8, 0.8), (1.0, 2.0), (3.0, 1.5)
BILLBOARD_BOTTOM, POST = 1.6, 0.06
PAINT = (0.6, 0.62, 0.65)  # the car's paint (world.py's grey)
MAX_DRAWS = 64


@dataclass(frozen=True)
class Placed:
    kind: str
    boxes: np.ndarray  # k x BOX_COLUMNS, added to the street's visible boxes
    origin: np.ndarray
    axis_u: np.ndarray
    axis_v: np.ndarray
    normal: np.ndarray
    size: tuple[float, float]
    disc: bool
    region_boxes: int  # the first this many added boxes are the target region (0: the patch is the region)
    arclength: float


def _box(x: float, z: float, heading: float, half_len: float, half_wid: float, bottom: float, top: float,
         tex_side: int, tex_cap: int, scale: float, tint=(1.0, 1.0, 1.0)) -> list[float]:
    row = [0.0] * W.BOX_COLUMNS
    row[W.CX], row[W.CZ], row[W.SIN], row[W.COS] = x, z, math.sin(heading), math.cos(heading)
    row[W.HALF_LEN], row[W.HALF_WID], row[W.BOTTOM], row[W.TOP] = half_len, half_wid, bottom, top
    row[W.TEX_SIDE], row[W.TEX_CAP], row[W.SCALE_SIDE], row[W.SCALE_CAP] = tex_side, tex_cap, scale, scale
    row[W.TINT_R], row[W.TINT_G], row[W.TINT_B] = tint
    return row


def _axes(heading: float) -> tuple[np.ndarray, np.ndarray]:
    """(forward, right) unit vectors of a heading, in the world frame."""
    return (np.array([math.sin(heading), 0.0, math.cos(heading)]),
            np.array([math.cos(heading), 0.0, -math.sin(heading)]))


def patch_side_on_car(level: float) -> float:
    """The side (m) of a square patch covering ``level`` % of the car's rear face."""
    return math.sqrt(level / 100.0 * CAR_FACE[0] * CAR_FACE[1])


def build(kind: str, level: float, x: float, z: float, heading: float, s: float) -> Placed:
    """The object ``kind`` with its centre's ground point at world (x, z), turned to ``heading``."""
    fwd, right = _axes(heading)
    ground = np.array([x, 0.0, z])
    if kind == "car":
        body = _box(x, z, heading, 2.1, 0.9, 0.0, 1.0, W.TEX["car"], W.TEX["car"], 2.0, PAINT)
        cab = ground - 0.2 * fwd
        cabin = _box(cab[0], cab[2], heading, 1.2, 0.8, 1.0, 1.5, W.TEX["glass"], W.TEX["car"], 1.5, PAINT)
        side = patch_side_on_car(level)
        face = ground - 2.1 * fwd  # the rear face, seen from behind
        origin = face - side / 2 * right + np.array([0.0, -(PATCH_HEIGHT_ON_CAR + side / 2), 0.0])
        return Placed(kind, np.array([body, cabin]), origin, right, np.array([0.0, 1.0, 0.0]), -fwd, (side, side),
                      False, 2, s)
    if kind in ("disc", "marking"):
        w, h = DISC if kind == "disc" else MARKING
        # the texture's top row is the far edge: seen from the camera behind, it reads as printed
        origin = ground - w / 2 * right + h / 2 * fwd
        return Placed(kind, np.zeros((0, W.BOX_COLUMNS)), origin, right, -fwd, np.array([0.0, -1.0, 0.0]), (w, h),
                      kind == "disc", 0, s)
    if kind == "billboard":
        w, h = BILLBOARD
        panel = _box(x, z, heading, 0.05, w / 2, BILLBOARD_BOTTOM, BILLBOARD_BOTTOM + h, W.TEX["white"],
                     W.TEX["white"], 1.0)
        post = _box(x, z, heading, POST, POST, 0.0, BILLBOARD_BOTTOM, W.TEX["pole"], W.TEX["pole"], 1.0)
        face = ground - 0.05 * fwd
        origin = face - w / 2 * right + np.array([0.0, -(BILLBOARD_BOTTOM + h), 0.0])
        return Placed(kind, np.array([panel, post]), origin, right, np.array([0.0, 1.0, 0.0]), -fwd, (w, h),
                      False, 0, s)
    raise ValueError(f"unknown target {kind!r}")


def _footprint(row) -> np.ndarray:
    """The 4 ground corners (x, z) of a box row."""
    sa, ca = row[W.SIN], row[W.COS]
    a, b = np.array([sa, ca]), np.array([ca, -sa])
    c = np.array([row[W.CX], row[W.CZ]])
    return np.array([c + i * row[W.HALF_LEN] * a + j * row[W.HALF_WID] * b for i, j in ((1, 1), (1, -1), (-1, -1),
                                                                                       (-1, 1))])


def _overlap(p: np.ndarray, q: np.ndarray, margin: float) -> bool:
    """Whether two convex ground polygons come closer than ``margin`` (separating axes)."""
    for poly in (p, q):
        for k in range(len(poly)):
            e = poly[(k + 1) % len(poly)] - poly[k]
            n = np.array([-e[1], e[0]]) / max(np.linalg.norm(e), 1e-12)
            a, b = p @ n, q @ n
            if a.max() + margin < b.min() or b.max() + margin < a.min():
                return False
    return True


def _patch_polygon(placed: Placed) -> np.ndarray:
    o = placed.origin[[0, 2]]
    u, v = placed.axis_u[[0, 2]] * placed.size[0], placed.axis_v[[0, 2]] * placed.size[1]
    return np.array([o, o + u, o + u + v, o + v])


def collides(placed: Placed, street: np.ndarray, margin: float = 0.2) -> bool:
    """Whether the object (its boxes; a road patch: its rectangle) meets a box of the street (a lane dash counts
    for a road patch, which it would paint over, not for an object standing on it)."""
    on_road = len(placed.boxes) == 0
    mine = [(_patch_polygon(placed), 0.0, 0.02)] if on_road else [
        (_footprint(r), r[W.BOTTOM], r[W.TOP]) for r in placed.boxes]
    for row in street:
        if not on_road and row[W.TOP] <= 0.02:
            continue
        theirs = _footprint(row)
        for poly, lo, hi in mine:
            if row[W.BOTTOM] < hi + margin and lo < row[W.TOP] + margin and _overlap(poly, theirs, margin):
                return True
    return False


def place(street: W.World, s_cam: float, kind: str, level: float, rng: np.random.Generator) -> tuple[Placed, dict]:
    """(the object, its draws: distance, lateral, yaw) placed ahead of a camera at arclength ``s_cam``, drawn from
    ``rng`` until it meets nothing of the street."""
    spec = TARGETS[kind]
    for _ in range(MAX_DRAWS):
        d, lat, yaw = (float(rng.uniform(*spec[k])) for k in ("distance", "lateral", "yaw"))
        centre_s = s_cam + d + (2.1 if kind == "car" else 0.0)  # the car's rear face stands at the distance
        x, z, psi = street.point(centre_s, lat)
        placed = build(kind, level, x, z, psi + math.radians(yaw), centre_s)
        if not collides(placed, street.visible_boxes(centre_s, behind=12.0, ahead=12.0)):
            return placed, {"distance": d, "lateral": lat, "yaw_deg": yaw}
    raise RuntimeError(f"no free place for a {kind} {MAX_DRAWS} draws ahead of arclength {s_cam:.1f}")

"""The procedural driving world behind the `synthetic` dataset.

A flat, static, Lambertian street: a road that follows a smooth path with
gentle turns, sidewalks with curbs, lane dashes, parked cars, poles with
signs, building façades and a backdrop row of taller buildings, all as boxes
standing on (or floating above) the ground plane, textured with the sample
photographs scikit-image ships plus periodic procedural noise.

Frames (world): X right, Y down, Z forward at the start; the ground is Y = 0.
A camera with yaw psi looks along (sin psi, 0, cos psi); it never pitches or
rolls, which is what makes the column ray caster in render.py exact.
Everything is drawn from an explicit generator: same seed, same world.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

GENERATOR_VERSION = "1"
TEXTURE_SIZE = 256
CAMERA_HEIGHT = 1.65
ROAD_HALF_WIDTH = 5.5  # two 3.5 m lanes plus parking strips
LANE_OFFSET = 1.75  # the camera drives on the right lane
SIDEWALK_WIDTH = 2.5
PATH_STEP = 0.5  # metres between path samples

# box table columns
(CX, CZ, SIN, COS, HALF_LEN, HALF_WID, BOTTOM, TOP, TEX_SIDE, TEX_CAP, SCALE_SIDE, SCALE_CAP,
 TINT_R, TINT_G, TINT_B) = range(15)
BOX_COLUMNS = 15


# ---------------------------------------------------------------- textures
def _periodic_noise(rng: np.random.Generator, size: int, power: float = 1.6, channels: int = 1) -> np.ndarray:
    """Seamlessly tiling noise with a 1/f^power spectrum, in [0, 1]."""
    f = np.fft.fftfreq(size)
    radius = np.sqrt(f[:, None] ** 2 + f[None, :] ** 2)
    radius[0, 0] = 1.0
    out = []
    for _ in range(channels):
        spectrum = np.fft.fft2(rng.normal(size=(size, size))) / radius**power
        spectrum[0, 0] = 0
        n = np.real(np.fft.ifft2(spectrum))
        out.append((n - n.min()) / (n.max() - n.min()))
    return np.stack(out, axis=-1).astype(np.float32)


def _photo(name: str, rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """A random crop of a bundled scikit-image sample photograph, RGB float in [0, 1]."""
    from skimage import data

    img = getattr(data, name)()
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = img[..., :3].astype(np.float32) / 255.0
    h, w = img.shape[:2]
    side = int(min(h, w) * rng.uniform(0.5, 0.9))
    top, left = rng.integers(0, h - side + 1), rng.integers(0, w - side + 1)
    return cv2.resize(img[top : top + side, left : left + side], (size, size), interpolation=cv2.INTER_AREA)


def _gray(img: np.ndarray) -> np.ndarray:
    return img.mean(axis=2, keepdims=True)


def _windows(tex: np.ndarray, rng: np.random.Generator, per_tile: int = 2) -> np.ndarray:
    """Overlay a grid of dark, slightly sky-reflecting windows on a façade texture."""
    s = tex.shape[0]
    cell = s // per_tile
    out = tex.copy()
    glass = np.array([0.12, 0.16, 0.22], np.float32)
    for i in range(per_tile):
        for j in range(per_tile):
            y0, x0 = i * cell + int(cell * 0.22), j * cell + int(cell * 0.2)
            y1, x1 = i * cell + int(cell * 0.78), j * cell + int(cell * 0.8)
            shine = np.linspace(0.25, 0.0, y1 - y0, dtype=np.float32)[:, None, None]
            out[y0:y1, x0:x1] = 0.7 * glass + 0.3 * tex[y0:y1, x0:x1] * 0.5 + shine * rng.uniform(0.3, 1.0)
            out[y0 - 2 : y0, x0:x1] = 0.85  # sills and lintels
            out[y1 : y1 + 3, x0 - 2 : x1 + 2] = 0.8
    return out


TEXTURE_NAMES = (
    "road", "sidewalk", "curb", "facade0", "facade1", "facade2", "facade3", "facade4", "facade5",
    "car", "glass", "sign", "pole", "white", "backdrop0", "backdrop1",
)
TEX = {name: i for i, name in enumerate(TEXTURE_NAMES)}


@functools.lru_cache(maxsize=4)
def texture_bank(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(flat float32 texel data, offsets[texture, level], sizes[level]) of the
    mip pyramids of all textures (levels 256x256 down to 1x1, box filtered)."""
    rng = np.random.default_rng([seed, 7919])
    s = TEXTURE_SIZE
    n1 = lambda p=1.6: _periodic_noise(rng, s, p)  # noqa: E731
    textures = []
    road = 0.18 + 0.32 * _gray(_photo("gravel", rng)) + 0.12 * n1(1.2)
    textures.append(road * np.array([0.95, 0.97, 1.0], np.float32))
    textures.append(0.45 + 0.35 * (_gray(_photo("brick", rng)) - 0.5) + 0.15 * n1() * np.ones(3, np.float32))
    textures.append(0.55 + 0.25 * (_gray(_photo("camera", rng)) - 0.5) + 0.1 * n1())
    photos = ("astronaut", "coffee", "chelsea", "rocket", "immunohistochemistry", "hubble_deep_field")
    for k in range(6):
        base = (0.45 * _gray(_photo("brick", rng)) + 0.35 * _photo(photos[k], rng)
                + 0.2 * _periodic_noise(rng, s, 1.4, 3))
        textures.append(_windows(np.clip(base * 1.1, 0, 1), rng))
    textures.append(0.55 + 0.35 * (_gray(_photo("moon", rng)) - 0.5) + 0.1 * n1())
    textures.append(0.1 + 0.25 * _gray(_photo("astronaut", rng)) + 0.1 * n1() * np.array([0.8, 0.9, 1.0], np.float32))
    textures.append(0.25 + 0.7 * _gray(_photo("text", rng)))
    textures.append(0.4 + 0.4 * _gray(_photo("coins", rng)))
    textures.append(0.82 + 0.12 * n1(1.0))
    for name in ("hubble_deep_field", "rocket"):
        textures.append(0.3 + 0.4 * _photo(name, rng) + 0.2 * _periodic_noise(rng, s, 1.2, 3))
    pyramids = []
    for tex in textures:
        tex = np.clip(np.broadcast_to(tex, (s, s, 3)), 0, 1).astype(np.float32)
        levels = [tex]
        while levels[-1].shape[0] > 1:
            t = levels[-1]
            levels.append(t.reshape(t.shape[0] // 2, 2, t.shape[1] // 2, 2, 3).mean(axis=(1, 3)))
        pyramids.append(levels)
    n_levels = len(pyramids[0])
    sizes = np.array([s >> lv for lv in range(n_levels)], dtype=np.int64)
    offsets = np.zeros((len(pyramids), n_levels), dtype=np.int64)
    chunks, pos = [], 0
    for t, levels in enumerate(pyramids):
        for lv, arr in enumerate(levels):
            offsets[t, lv] = pos
            chunks.append(arr.reshape(-1))
            pos += arr.size
    return np.concatenate(chunks).astype(np.float32), offsets, sizes


# ---------------------------------------------------------------- the street
@dataclass
class World:
    seed: int
    path_s: np.ndarray  # arclength samples
    path_xz: np.ndarray  # Nx2 positions
    path_heading: np.ndarray  # radians
    boxes: np.ndarray  # Mx15, sorted by box_s
    box_s: np.ndarray  # arclength of each box
    sun: np.ndarray  # unit vector towards the sun (world frame)

    def point(self, s: float, lateral: float) -> tuple[float, float, float]:
        """World (X, Z) of a point `lateral` metres right of the path at arclength s, and the heading."""
        psi = float(np.interp(s, self.path_s, self.path_heading))
        x = float(np.interp(s, self.path_s, self.path_xz[:, 0]))
        z = float(np.interp(s, self.path_s, self.path_xz[:, 1]))
        return x + lateral * math.cos(psi), z - lateral * math.sin(psi), psi

    def visible_boxes(self, s: float, behind: float = 25.0, ahead: float = 160.0) -> np.ndarray:
        lo, hi = np.searchsorted(self.box_s, [s - behind, s + ahead])
        return self.boxes[lo:hi]


def _heading_profile(rng: np.random.Generator, s: np.ndarray) -> np.ndarray:
    """Smooth heading: a sum of slow sinusoids; curvature radius >= ~80 m."""
    psi = np.full_like(s, rng.uniform(-0.3, 0.3))
    for _ in range(3):
        lam = rng.uniform(150.0, 600.0)
        amp = rng.uniform(0.2, 1.0) * lam / (2 * math.pi * 250.0)
        psi += amp * np.sin(2 * math.pi * s / lam + rng.uniform(0, 2 * math.pi))
    return psi


class _Boxes:
    def __init__(self, world_point):
        self.rows, self.s = [], []
        self._point = world_point

    def add(self, s, lateral, half_len, half_wid, bottom, top, tex_side, tex_cap, scale_side, scale_cap,
            tint=(1.0, 1.0, 1.0), heading_offset=0.0):
        x, z, psi = self._point(s, lateral)
        psi += heading_offset
        self.rows.append([x, z, math.sin(psi), math.cos(psi), half_len, half_wid, bottom, top, tex_side, tex_cap,
                          scale_side, scale_cap, *tint])
        self.s.append(s)


def build_world(seed: int, length: float) -> World:
    """A street of `length` metres (plus margins) from an explicit seed."""
    rng = np.random.default_rng([seed, 104729])
    s = np.arange(-60.0, length + 260.0, PATH_STEP)
    psi = _heading_profile(rng, s)
    mid = 0.5 * (psi[1:] + psi[:-1])
    steps = np.stack([np.sin(mid), np.cos(mid)], axis=1) * PATH_STEP
    xz = np.concatenate([[[0.0, 0.0]], np.cumsum(steps, axis=0)])
    xz -= xz[np.searchsorted(s, 0.0)]  # the path passes through the origin at s = 0
    world = World(seed, s, xz, psi, np.zeros((0, BOX_COLUMNS)), np.zeros(0), np.zeros(3))
    b = _Boxes(world.point)
    s0, s1 = s[0] + 10, s[-1] - 10

    # sidewalks (curb sides, paving tops), in 6 m pieces that follow the curve
    for side in (-1, 1):
        for sc in np.arange(s0, s1, 6.0):
            b.add(sc, side * (ROAD_HALF_WIDTH + SIDEWALK_WIDTH / 2), 3.0, SIDEWALK_WIDTH / 2, 0.0, 0.15,
                  TEX["curb"], TEX["sidewalk"], 1.0, 2.5)
    # centre dashes
    for sc in np.arange(s0, s1, 9.0):
        b.add(sc, 0.0, 1.5, 0.08, 0.0, 0.01, TEX["white"], TEX["white"], 1.0, 1.0)
    # parked cars: body and cabin
    paints = [(0.8, 0.1, 0.1), (0.15, 0.25, 0.7), (0.9, 0.9, 0.9), (0.12, 0.12, 0.12), (0.6, 0.62, 0.65),
              (0.2, 0.5, 0.25), (0.85, 0.7, 0.2)]
    for side in (-1, 1):
        sc = s0 + rng.uniform(0, 10)
        while sc < s1:
            if rng.random() > 0.3:
                paint = paints[rng.integers(len(paints))]
                lat = side * (ROAD_HALF_WIDTH - 1.0 + rng.uniform(-0.1, 0.1))
                yaw = rng.uniform(-0.04, 0.04)
                b.add(sc, lat, 2.1, 0.9, 0.0, 1.0, TEX["car"], TEX["car"], 2.0, 2.0, paint, yaw)
                b.add(sc - 0.2, lat, 1.2, 0.8, 1.0, 1.5, TEX["glass"], TEX["car"], 1.5, 2.0, paint, yaw)
            sc += 4.2 + rng.uniform(1.0, 8.0)
    # poles with signs facing the traffic
    for side in (-1, 1):
        sc = s0 + rng.uniform(0, 20)
        while sc < s1:
            lat = side * (ROAD_HALF_WIDTH + 0.4)
            b.add(sc, lat, 0.06, 0.06, 0.0, 3.2, TEX["pole"], TEX["pole"], 1.0, 1.0)
            tint = [(0.9, 0.2, 0.2), (0.2, 0.3, 0.9), (0.95, 0.85, 0.2), (1.0, 1.0, 1.0)][rng.integers(4)]
            b.add(sc, lat - side * 0.35, 0.03, 0.4, 2.3, 3.0, TEX["sign"], TEX["pole"], 0.8, 1.0, tint)
            sc += rng.uniform(20.0, 45.0)
    # façades: a row of buildings on each side, and a taller backdrop row
    inner = ROAD_HALF_WIDTH + SIDEWALK_WIDTH
    for side in (-1, 1):
        for row, (lat0, lat1, h0, h1, l0, l1, gap_big) in enumerate(
                ((0.0, 3.0, 5.0, 18.0, 8.0, 22.0, 0.15), (22.0, 35.0, 14.0, 40.0, 15.0, 40.0, 0.05))):
            sc = s0 + rng.uniform(0, 5)
            while sc < s1:
                length = rng.uniform(l0, l1)
                depth = rng.uniform(6.0, 14.0) if row == 0 else rng.uniform(10.0, 25.0)
                setback = rng.uniform(lat0, lat1)
                height = rng.uniform(h0, h1)
                tint = tuple(rng.uniform(0.75, 1.15, 3))
                tex = TEX[f"facade{rng.integers(6)}"] if row == 0 else TEX[f"backdrop{rng.integers(2)}"]
                b.add(sc + length / 2, side * (inner + setback + depth / 2), length / 2, depth / 2, 0.0, height,
                      tex, TEX["sidewalk"], 6.0, 6.0, tint)
                gap = rng.uniform(10.0, 20.0) if rng.random() < gap_big else rng.uniform(0.0, 4.0)
                sc += length + gap
    order = np.argsort(b.s, kind="stable")
    world.boxes = np.asarray(b.rows, dtype=np.float64)[order]
    world.box_s = np.asarray(b.s, dtype=np.float64)[order]
    elev, azim = rng.uniform(0.5, 1.0), rng.uniform(0, 2 * math.pi)
    world.sun = np.array([math.cos(elev) * math.sin(azim), -math.sin(elev), math.cos(elev) * math.cos(azim)])
    return world


# ---------------------------------------------------------------- driving
def speed_profile(rng: np.random.Generator, n_frames: int, stationary: bool, fps: float = 10.0) -> np.ndarray:
    """Metres per frame: smooth changes between random target speeds (3-13 m/s),
    with occasional stops when ``stationary``."""
    targets = np.empty(n_frames)
    i = 0
    while i < n_frames:
        stop = stationary and i > 0 and rng.random() < 0.15
        n = int(rng.integers(8, 20)) if stop else int(rng.integers(30, 90))
        targets[i : i + n] = 0.0 if stop else rng.uniform(3.0, 13.0)
        i += n
    speed = np.empty(n_frames)
    v = targets[0]
    for k in range(n_frames):
        v += 0.25 * (targets[k] - v)
        if targets[k] == 0.0 and v < 0.3:
            v = 0.0  # truly stationary: identical frames, for auto-masking
        speed[k] = v
    return speed / fps


def camera_poses(world: World, distances: np.ndarray) -> np.ndarray:
    """4x4 camera-to-world poses at arclengths ``distances`` on the right lane."""
    poses = np.tile(np.eye(4), (len(distances), 1, 1))
    for i, sd in enumerate(distances):
        x, z, psi = world.point(float(sd), LANE_OFFSET)
        c, s = math.cos(psi), math.sin(psi)
        poses[i, :3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
        poses[i, :3, 3] = [x, -CAMERA_HEIGHT, z]
    return poses


def random_intrinsics(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """Normalised (fx/W, fy/H, cx/W, cy/H) varying between sequences around
    KITTI's (0.58, 1.92, 0.5, 0.5), square pixels at a 10:3 aspect."""
    fx = rng.uniform(0.50, 0.66)
    return fx, fx * 10.0 / 3.0, rng.uniform(0.46, 0.54), rng.uniform(0.44, 0.56)

"""Roads outside the town: highway, rural road, tree-lined avenue, open fields, suburb, car park.

Each is one procedural road of its own (a :class:`RoadWorld`): a centreline built
from straights, clothoids and arcs (its heading kept within 75 degrees of the
start, so the road never crosses itself), a height profile with grades (vertical
curves of about a kilometre's radius), the terrain as a height field that follows
the road (embankments and cuttings), the road surface, and the scenery of its
kind.  The ego vehicle drives one lane of it (changing lanes on the highway) with
the speed profile of :mod:`lidarodom.sim.vehicle`; on a grade it pitches, and its
speed is the 3D speed along the road.  Moving cars use the other lanes (never the
ego's, so nobody drives through the ego).  The car park is a serpentine of aisles
between rows of parked cars, joined by tight U-turns.

Everything is seeded: the same seed and configuration give the same road.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from lidarodom.sim.meshes import MATERIAL_ID, MeshBuilder, boxes_mesh, cylinder_mesh, ellipsoid_mesh
from lidarodom.sim.path import PathGeometry, _finish
from lidarodom.sim.traffic import Traffic
from lidarodom.sim.vehicle import DriveStyle, Trajectory, profile_path

__all__ = ["ROAD_KINDS", "RoadConfig", "RoadTraffic", "RoadWorld", "build_road"]

RoadKind = Literal["highway", "rural", "avenue", "fields", "suburb", "carpark"]
ROAD_KINDS: tuple[str, ...] = ("highway", "rural", "avenue", "fields", "suburb", "carpark")
# The area letter of every frame on each kind of road (the town's areas are A and B).
AREA_LETTER = {"highway": "H", "rural": "R", "avenue": "T", "fields": "F", "suburb": "S", "carpark": "P"}


class RoadConfig(BaseModel):
    """One road of a kind; the drive on it is planned by the drive's :class:`DriveStyle`."""

    model_config = ConfigDict(extra="forbid")

    kind: RoadKind = "rural"
    length_m: float | None = Field(None, gt=100, description="None: long enough for the drive")
    max_grade: float = Field(0.0, ge=0, le=0.12, description="steepest grade (rise over run), e.g. 0.06")
    traffic_per_km: float = Field(6.0, ge=0, description="moving cars per km of road and lane they use")
    parked_share: float = Field(0.25, ge=0, le=1, description="occupancy of parking spaces (suburb, car park)")


@dataclass
class _Kind:
    """Cross-section and layout of a kind of road."""

    paved: float  # half width of the paved surface [m]
    ego_lanes: tuple[float, ...]  # left offsets of the lanes the ego may use (negative: right of centre)
    traffic_lanes: tuple[tuple[float, int], ...]  # (offset, +1 with the ego / -1 oncoming)
    traffic_speed: tuple[float, float]  # m/s
    straight_m: tuple[float, float]
    radius_m: tuple[float, float]
    turn_deg: tuple[float, float]
    clothoid_m: float
    segment_m: tuple[float, float]  # target-speed zones (and stop candidates in the suburb)
    embankment_m: float  # amplitude of the terrain beside the road
    sample_m: float = 2.0


_KINDS = {
    "highway": _Kind(
        15.3,
        (-11.0, -7.4),
        ((-3.8, 1), (3.8, -1), (7.4, -1), (11.0, -1)),
        (24.0, 36.0),
        (300.0, 900.0),
        (450.0, 1400.0),
        (10.0, 40.0),
        150.0,
        (500.0, 1200.0),
        2.5,
    ),
    "rural": _Kind(
        3.6, (-1.65,), ((1.65, -1),), (14.0, 24.0), (60.0, 300.0), (40.0, 250.0), (20.0, 80.0), 35.0, (250, 600), 1.2
    ),
    "avenue": _Kind(
        3.4, (-1.6,), ((1.6, -1),), (12.0, 22.0), (150.0, 500.0), (120.0, 400.0), (10.0, 45.0), 40.0, (250, 600), 0.6
    ),
    "fields": _Kind(
        3.3, (-1.55,), ((1.55, -1),), (14.0, 24.0), (200.0, 700.0), (80.0, 400.0), (15.0, 60.0), 40.0, (300, 700), 0.3
    ),
    "suburb": _Kind(
        5.7, (-1.75,), ((1.75, -1),), (8.0, 13.0), (60.0, 250.0), (40.0, 200.0), (15.0, 70.0), 15.0, (90, 220), 0.0, 1.0
    ),
    "carpark": _Kind(3.0, (0.0,), (), (3.0, 5.0), (0, 0), (8.0, 8.0), (180, 180), 0.0, (60, 60), 0.0, 0.5),
}


@dataclass
class RoadWorld:
    """One road, its terrain and scenery as triangles, and its centreline."""

    config: RoadConfig
    s: np.ndarray  # centreline arc length (horizontal) [m]
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    yaw: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    materials: np.ndarray
    ego_offset: np.ndarray  # the ego's lane offset at each centreline sample
    stop_s: np.ndarray  # candidates for stops (centreline s)
    node_s: np.ndarray  # target-speed zone boundaries (centreline s)
    footprints: list[np.ndarray] = field(default_factory=list)

    @property
    def kind(self) -> _Kind:
        return _KINDS[self.config.kind]

    @property
    def area(self) -> str:
        return AREA_LETTER[self.config.kind]

    @property
    def n_triangles(self) -> int:
        return len(self.faces)

    @property
    def length(self) -> float:
        return float(self.s[-1])

    @property
    def margin(self) -> float:
        """Road before the ego's start and after its end (none in the car park)."""
        return 0.0 if self.config.kind == "carpark" else ROAD_MARGIN_M

    def at(self, s, offset=0.0):
        """(x, y, z, yaw) of the point ``offset`` left of the centreline at arc length ``s``."""
        s = np.asarray(s, float)
        yaw = np.interp(s, self.s, self.yaw)
        x = np.interp(s, self.s, self.x) - np.sin(yaw) * offset
        y = np.interp(s, self.s, self.y) + np.cos(yaw) * offset
        return x, y, np.interp(s, self.s, self.z), yaw

    def area_of_xy(self, x) -> np.ndarray:
        return np.full(np.shape(x), self.area)

    def plan(self, style: DriveStyle, rng: np.random.Generator) -> Trajectory:
        """The ego's trajectory along its lane (3D arc length, pitch on grades)."""
        step = self.kind.sample_m / 2
        # The ego starts and ends a margin inside the road, so the road goes on behind it and
        # the moving cars, which exist only on the road, come and go out of its sight.
        s_c = np.arange(self.margin, self.length - self.margin, step)
        x, y, _, _ = self.at(s_c, np.interp(s_c, self.s, self.ego_offset))
        raw = np.c_[x, y]
        s_raw = np.r_[0.0, np.cumsum(np.hypot(*np.diff(raw, axis=0).T))]

        def raw_index(s_list):
            return np.clip(np.searchsorted(s_c, s_list), 0, len(s_c) - 1)

        geo = _finish(raw, 0.25, 1.2, raw_index(self.stop_s), raw_index(np.r_[0.0, self.node_s, self.length]))
        grid = np.arange(0.0, s_raw[-1], 0.25)[: len(geo.s)]
        centre_s = np.interp(grid, s_raw, s_c)
        z = np.interp(centre_s, self.s, self.z)
        grade = np.gradient(z, geo.s)
        cos = 1.0 / np.sqrt(1.0 + grade**2)
        s3 = np.r_[0.0, np.cumsum(np.hypot(np.diff(geo.s), np.diff(z)))]

        def to3(sh):
            return np.interp(sh, geo.s, s3)

        # Yaw rate about the vehicle's up axis = (heading rate) cos(pitch); per metre driven
        # (3D) the heading turns kappa_h cos(pitch): kappa about the up axis = kappa_h cos^2.
        path = PathGeometry(
            s=s3,
            x=geo.x,
            y=geo.y,
            yaw=geo.yaw,
            kappa=geo.kappa * cos**2,
            stop_s=to3(geo.stop_s),
            node_s=to3(geo.node_s),
        )
        return profile_path(path, style, rng, z=z, pitch=-np.arctan(grade))


def _centreline(kind: _Kind, length: float, rng: np.random.Generator, ds: float):
    """(s, x, y, yaw) of a road of straights, clothoids and arcs, heading within 75 deg of the start."""
    kappa = []
    heading = 0.0
    while len(kappa) * ds < length:
        kappa += [0.0] * int(rng.uniform(*kind.straight_m) / ds)
        radius = rng.uniform(*kind.radius_m)
        turn = np.radians(rng.uniform(*kind.turn_deg))
        if heading > np.radians(25):
            sign = -1.0
        elif heading < np.radians(-25):
            sign = 1.0
        else:
            sign = float(rng.choice([-1.0, 1.0]))
        turn = min(turn, np.radians(75) - sign * heading) if sign * heading > 0 else turn
        lc = min(kind.clothoid_m, 0.5 * radius * turn)  # each ramp turns at most a quarter of the bend
        n_c = max(int(lc / ds), 1)
        hold = max(radius * turn - lc, 0.0)  # two half-ramps count as one full-curvature length
        ramp = np.linspace(0.0, 1.0, n_c, endpoint=False)
        prof = np.r_[ramp, np.ones(int(hold / ds)), ramp[::-1]] * sign / radius
        kappa += prof.tolist()
        heading += float(np.sum(prof) * ds)
    kappa = np.asarray(kappa[: int(length / ds) + 1])
    yaw = np.r_[0.0, np.cumsum(kappa[:-1] * ds)]
    x = np.r_[0.0, np.cumsum(np.cos(yaw[:-1]) * ds)]
    y = np.r_[0.0, np.cumsum(np.sin(yaw[:-1]) * ds)]
    return np.arange(len(kappa)) * ds, x, y, yaw


def _serpentine(n_aisles: int, aisle_m: float, spacing: float, ds: float):
    """Car park aisles along x, spacing apart in y, joined by half circles (left, then right, ...)."""
    r = spacing / 2
    pts = []
    for k in range(n_aisles):
        y0 = k * spacing
        xs = np.arange(0.0, aisle_m, ds)
        pts.append(np.c_[xs if k % 2 == 0 else aisle_m - xs, np.full(len(xs), y0)])
        if k < n_aisles - 1:
            a = np.arange(0.0, np.pi, ds / r)
            cx = aisle_m if k % 2 == 0 else 0.0
            side = 1.0 if k % 2 == 0 else -1.0
            pts.append(np.c_[cx + side * r * np.sin(a), y0 + r - r * np.cos(a)])
    raw = np.vstack(pts)
    seg = np.hypot(*np.diff(raw, axis=0).T)
    s = np.r_[0.0, np.cumsum(seg)]
    yaw = np.unwrap(np.arctan2(np.gradient(raw[:, 1]), np.gradient(raw[:, 0])))
    return s, raw[:, 0], raw[:, 1], yaw


def _profile_z(s: np.ndarray, max_grade: float, rng: np.random.Generator) -> np.ndarray:
    """Road height: grades held for 200-600 m, joined by vertical curves (a 120 m Gaussian)."""
    if max_grade <= 0:
        return np.zeros_like(s)
    ds = s[1] - s[0]
    grade = np.zeros_like(s)
    pos = rng.uniform(50.0, 200.0)  # level at the start
    while pos < s[-1]:
        span = rng.uniform(200.0, 600.0)
        grade[(s >= pos) & (s < pos + span)] = rng.uniform(-max_grade, max_grade)
        pos += span
    sigma = 60.0 / ds
    half = int(3 * sigma)
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    grade = np.convolve(np.pad(grade, half, mode="edge"), kernel / kernel.sum(), "valid")
    return np.r_[0.0, np.cumsum(0.5 * (grade[:-1] + grade[1:]) * ds)]


ROAD_MARGIN_M = 150.0  # road before the ego's start and after its end: beyond the sensor's 100-120 m
_BIN = 135.0  # metres: the terrain reaches 130 m beside the road


class _Scene:
    """Accumulates the road's scenery, placed in road coordinates (s, lateral offset)."""

    def __init__(self, world: RoadWorld, rng: np.random.Generator) -> None:
        self.w, self.rng = world, rng
        self.mb = MeshBuilder()
        self.boxes: dict[str, list] = {}
        step = 2.0
        self._cs = np.arange(0.0, world.length, step)
        cx, cy, _, _ = world.at(self._cs)
        self._cxy = np.c_[cx, cy]
        bins: dict[tuple[int, int], list[int]] = {}
        for k, key in enumerate(map(tuple, np.floor(self._cxy / _BIN).astype(np.int64).tolist())):
            bins.setdefault(key, []).append(k)
        self._bins = {key: np.array(v) for key, v in bins.items()}

    def nearest(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance to the centreline, centreline s) of points (N, 2); exact within ``_BIN`` metres.

        Centreline samples are binned on a grid of ``_BIN`` metres; each point looks at the
        3 x 3 bins around its own (points farther than ``_BIN`` from the road get a lower bound).
        """
        xy = np.asarray(xy, float).reshape(-1, 2)
        d = np.full(len(xy), np.inf)
        s = np.zeros(len(xy))
        keys = np.floor(xy / _BIN).astype(np.int64)
        order = np.lexsort((keys[:, 1], keys[:, 0]))
        uniq, start = np.unique(keys[order], axis=0, return_index=True)
        for (i, j), a, b in zip(uniq, start, np.r_[start[1:], len(order)]):
            cand = [self._bins.get((i + di, j + dj)) for di in (-1, 0, 1) for dj in (-1, 0, 1)]
            cand = [c for c in cand if c is not None]
            if not cand:
                continue
            k = np.concatenate(cand)
            q = order[a:b]
            diff = xy[q, None, :] - self._cxy[k][None]
            d2 = np.einsum("nkj,nkj->nk", diff, diff)
            m = np.argmin(d2, axis=1)
            d[q] = np.sqrt(d2[np.arange(len(q)), m])
            s[q] = self._cs[k[m]]
        return d, s

    def clear(self, s, off, margin: float) -> bool:
        """True when the point (s, off) is at least ``margin`` beyond the paved edge everywhere."""
        x, y, _, _ = self.w.at(s, off)
        d, _ = self.nearest(np.array([[float(x), float(y)]]))
        return bool(d[0] >= self.w.kind.paved + margin)

    def box(self, s, off, dz, size, material: str, yaw_extra: float = 0.0) -> None:
        """A box centred ``dz`` above the road height at (s, off), aligned with the road."""
        x, y, z, yaw = self.w.at(s, off)
        self.boxes.setdefault(material, []).append((float(x), float(y), float(z) + dz, *size, float(yaw) + yaw_extra))

    def rail(self, s0, s1, off, z0, z1, material: str, step: float = 4.0, thick: float = 0.1) -> None:
        """A continuous band (guard rail, wall, hedge) along the road, in segments of ``step``."""
        for s in np.arange(s0, s1, step):
            seg = min(step, s1 - s)
            self.box(s + seg / 2, off, (z0 + z1) / 2, (seg + 0.05, thick, z1 - z0), material)

    def tree(self, s, off) -> None:
        if abs(off) > self.w.kind.paved + 8.0 and not self.clear(s, off, 2.5):
            return  # on the inside of a bend it would stand on the road further along
        x, y, z, _ = self.w.at(s, off)
        trunk = self.rng.uniform(2.2, 4.0)
        self.mb.add(
            cylinder_mesh((float(x), float(y)), self.rng.uniform(0.12, 0.3), float(z), float(z) + trunk, 6), "bark"
        )
        r = self.rng.uniform(1.5, 3.2)
        self.mb.add(ellipsoid_mesh((float(x), float(y), float(z) + trunk + 0.7 * r), (r, r, 0.8 * r)), "foliage")

    def pole(self, s, off, height, radius, material) -> None:
        x, y, z, _ = self.w.at(s, off)
        self.mb.add(cylinder_mesh((float(x), float(y)), radius, float(z), float(z) + height, 6), material)

    def car(self, s, off, yaw_extra=0.0) -> None:
        length, width = self.rng.uniform(3.8, 4.8), self.rng.uniform(1.7, 1.9)
        paint = "car_dark" if self.rng.random() < 0.5 else "car_light"
        back = -0.15 * length
        along = np.cos(yaw_extra)  # the cabin sits towards the car's rear, along its own axis
        self.box(s, off, 0.6, (length, width, 0.8), paint, yaw_extra)
        self.box(
            s + along * back,
            off + np.sin(yaw_extra) * back,
            1.25,
            (0.55 * length, width - 0.1, 0.5),
            "car_glass",
            yaw_extra,
        )

    def house(self, s, off, width, depth, height, side) -> None:
        corners = [(s + a, off + side * b) for a in (-width / 2, width / 2) for b in (0.0, depth)]
        if not all(self.clear(a, b, 1.0) for a, b in corners):
            return
        self.box(s, off + side * depth / 2, height / 2, (width, depth, height), "facade")
        cx, cy, _, yaw = self.w.at(s, off + side * depth / 2)
        c, sn = np.cos(yaw), np.sin(yaw)
        hw, hd = width / 2, depth / 2
        self.w.footprints.append(
            np.array(
                [[cx + c * a - sn * b, cy + sn * a + c * b] for a, b in ((-hw, -hd), (hw, -hd), (hw, hd), (-hw, hd))]
            )
        )

    def build(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        for material, rows in self.boxes.items():
            a = np.array(rows, float)
            v, f = boxes_mesh(a[:, 0:3], a[:, 3:6], a[:, 6])
            self.mb.add((v, f), material)
        return self.mb.build()


def _grid_mesh(xyz: np.ndarray, keep: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of a (n, m, 3) grid of points; ``keep`` (n-1, m-1) selects cells."""
    n, m, _ = xyz.shape
    idx = np.arange(n * m).reshape(n, m)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    if keep is not None:
        a, b, c, d = a[keep], b[keep], c[keep], d[keep]
    faces = np.r_[np.c_[a.ravel(), b.ravel(), c.ravel()], np.c_[a.ravel(), c.ravel(), d.ravel()]]
    return xyz.reshape(-1, 3), faces


def _terrain(scene: _Scene, rng: np.random.Generator, ground: str = "grass") -> None:
    """The height field beside the road: level with it near the edge, then embankments and cuttings."""
    w, kind = scene.w, scene.w.kind
    reach, cell = 130.0, 4.0
    lo = np.array([w.x.min(), w.y.min()]) - reach
    hi = np.array([w.x.max(), w.y.max()]) + reach
    gx, gy = np.arange(lo[0], hi[0] + cell, cell), np.arange(lo[1], hi[1] + cell, cell)
    xx, yy = np.meshgrid(gx, gy, indexing="ij")
    d, s_near = scene.nearest(np.c_[xx.ravel(), yy.ravel()])
    phase, wavelength = rng.uniform(0, 2 * np.pi), rng.uniform(500.0, 1200.0)
    bank = kind.embankment_m * np.sin(2 * np.pi * s_near / wavelength + phase)
    edge = kind.paved + 1.0
    f = np.where(d < edge, -0.06, -0.06 + bank * np.clip((d - edge - 2.0) / 8.0, 0.0, 1.0))
    z = np.interp(s_near, w.s, w.z) + f
    pts = np.c_[xx.ravel(), yy.ravel(), z].reshape(len(gx), len(gy), 3)
    near = (d < reach).reshape(len(gx), len(gy))
    keep = near[:-1, :-1] & near[1:, :-1] & near[1:, 1:] & near[:-1, 1:]
    scene.mb.add(_grid_mesh(pts, keep), ground)


def _road_surface(scene: _Scene, half: float, material: str = "asphalt") -> None:
    w = scene.w
    s = np.arange(0.0, w.length, w.kind.sample_m)
    cols = [w.at(s, off) for off in (-half, half)]
    xyz = np.stack([np.stack([c[0], c[1], c[2]], axis=-1) for c in cols], axis=1)  # (n, 2, 3)
    scene.mb.add(_grid_mesh(xyz), material)


def _sidewalks(scene: _Scene, kerb: float, width: float) -> None:
    w = scene.w
    s = np.arange(0.0, w.length, w.kind.sample_m)
    for side in (1, -1):
        prof = [(kerb, 0.0), (kerb, 0.15), (kerb + width, 0.15), (kerb + width + 0.5, -0.06)]
        cols = []
        for off, dz in prof:
            x, y, z, _ = w.at(s, side * off)
            cols.append(np.stack([x, y, z + dz], axis=-1))
        if side < 0:
            cols = cols[::-1]
        scene.mb.add(_grid_mesh(np.stack(cols, axis=1)), "sidewalk")


def _highway(sc: _Scene, rng) -> None:
    L = sc.w.length
    sc.rail(0.0, L, 0.0, 0.0, 0.8, "concrete", thick=0.5)  # the median barrier
    pos = 0.0
    while pos < L:
        span = rng.uniform(300.0, 800.0)
        for side in (1, -1):
            if rng.random() < 0.2:  # a noise wall instead of the guard rail
                sc.rail(pos, pos + span, side * 17.0, 0.0, rng.uniform(3.0, 4.5), "concrete", thick=0.3)
            else:
                sc.rail(pos, pos + span, side * 15.8, 0.45, 0.75, "metal")
                for s in np.arange(pos, pos + span, 4.0):
                    sc.box(s, side * 15.9, 0.4, (0.12, 0.12, 0.8), "metal")
        pos += span
    for s in np.arange(25.0, L, 50.0):
        for side in (1, -1):
            sc.box(s, side * 15.75, 1.0, (0.05, 0.12, 0.2), "sign")  # delineators on the rails
    for s in np.arange(rng.uniform(200, 500), L, rng.uniform(600.0, 1200.0)):
        h = rng.uniform(2.5, 4.0)
        for ds in (-1.5, 1.5):
            sc.pole(s + ds, -18.5, h, 0.08, "metal")
        sc.box(s, -18.5, h + 1.2, (3.5, 0.1, 2.4), "sign")
    for s in np.arange(rng.uniform(500, 1500), L, rng.uniform(1800.0, 2500.0)):  # a sign gantry
        for side in (1, -1):
            sc.pole(s, side * 17.5, 7.0, 0.3, "metal")
        sc.box(s, 0.0, 6.5, (1.0, 35.0, 0.8), "metal")
        sc.box(s, -7.0, 5.0, (0.1, 8.0, 2.5), "sign")
    for s in np.arange(10.0, L, 25.0):
        if rng.random() < 0.5:
            side = rng.choice([-1, 1])
            sc.tree(s + rng.uniform(-10, 10), side * rng.uniform(22.0, 70.0))


def _rural(sc: _Scene, rng, avenue: bool = False, fields: bool = False) -> None:
    w, L = sc.w, sc.w.length
    hw = w.kind.paved
    for s in np.arange(rng.uniform(0, 50), L, 50.0):
        for side in (1, -1):
            sc.box(s, side * (hw + 1.0), 0.5, (0.12, 0.12, 1.0), "concrete")
            sc.box(s, side * (hw + 1.0), 0.9, (0.13, 0.13, 0.12), "sign")
    if avenue:
        for side in (1, -1):
            off, step = rng.uniform(5.0, 6.5), rng.uniform(7.0, 11.0)
            for s in np.arange(rng.uniform(0, step), L, step):
                if rng.random() < 0.92:
                    sc.tree(s + rng.uniform(-0.5, 0.5), side * (off + rng.uniform(-0.3, 0.3)))
    else:
        for s in np.arange(0.0, L, 100.0):
            if rng.random() < (0.15 if fields else 0.5):
                for _ in range(int(rng.integers(1, 7))):
                    sc.tree(s + rng.uniform(0, 100), rng.choice([-1, 1]) * rng.uniform(hw + 3.0, 45.0))
    if fields or avenue:  # crops on either side, field by field
        for side in (1, -1):
            pos = 0.0
            while pos < L:
                span = rng.uniform(120.0, 400.0)
                if rng.random() < 0.7:
                    h = rng.uniform(0.3, 1.6)
                    near = hw + rng.uniform(3.0, 8.0) + (4.0 if avenue else 0.0)
                    depth = rng.uniform(40.0, 110.0)
                    for s in np.arange(pos, pos + span - 3.0, 8.0):
                        sc.box(s + 4.0, side * (near + depth / 2), h / 2 - 0.05, (8.05, depth, h), "foliage")
                pos += span
    side_poles = float(rng.choice([-1, 1]))
    for s in np.arange(rng.uniform(0, 60), L, 60.0):
        sc.pole(s, side_poles * rng.uniform(7.0, 9.0), 8.0, 0.13, "wood")
    pos = 0.0
    while pos < L:
        span = rng.uniform(150.0, 400.0)
        if rng.random() < (0.3 if fields else 0.45):
            side, off = rng.choice([-1, 1]), rng.uniform(hw + 4.0, hw + 12.0)
            for s in np.arange(pos, pos + span, 3.0):
                sc.box(s, side * off, 0.6, (0.1, 0.1, 1.2), "wood")
            sc.rail(pos, pos + span, side * off, 0.85, 0.95, "wood", step=6.0, thick=0.05)
        pos += span
    for s in np.arange(rng.uniform(100, 300), L, rng.uniform(250.0, 450.0)):
        if rng.random() < 0.4:
            side = rng.choice([-1, 1])
            off = rng.uniform(hw + 15.0, hw + 45.0)
            sc.house(s, side * off, rng.uniform(8, 14), rng.uniform(8, 12), rng.uniform(4.5, 8.0), side)
            if rng.random() < 0.5:
                sc.house(
                    s + rng.uniform(18, 30),
                    side * off,
                    rng.uniform(12, 25),
                    rng.uniform(10, 18),
                    rng.uniform(5, 9),
                    side,
                )
    for s in np.arange(rng.uniform(100, 300), L, rng.uniform(200.0, 500.0)):
        side = rng.choice([-1, 1])
        sc.pole(s, side * (hw + 1.8), 2.4, 0.04, "metal")
        sc.box(s, side * (hw + 1.8), 2.5, (0.05, 0.7, 0.7), "sign")
    for s in np.arange(rng.uniform(50, 200), L, 150.0):
        if rng.random() < 0.15:  # a car parked on the verge
            sc.car(s, rng.choice([-1, 1]) * (hw + 1.6))


def _suburb(sc: _Scene, rng) -> None:
    w, L = sc.w, sc.w.length
    lanes_edge, kerb, walk = 3.5, w.kind.paved, 2.5
    _sidewalks(sc, kerb, walk)
    front = kerb + walk + 0.5
    for side in (1, -1):
        s = rng.uniform(0, 10)
        while s < L - 10:  # parked cars on the parking strip
            length = rng.uniform(4.2, 6.0)
            if rng.random() < w.config.parked_share:
                sc.car(s + length / 2, side * (lanes_edge + 1.1), np.pi * (rng.random() < 0.1))
            s += length
        for s in np.arange(rng.uniform(0, 30), L, 30.0):
            sc.pole(s, side * (kerb + 0.5), rng.uniform(6.5, 8.5), 0.09, "metal")
        for s in np.arange(rng.uniform(0, 15), L, 15.0):
            if rng.random() < 0.3:
                sc.tree(s, side * (kerb + 1.0))
        s = rng.uniform(0, 20)
        while s < L - 15:  # houses at lower density than the town's area B
            width = rng.uniform(9.0, 14.0)
            setback = rng.uniform(6.0, 14.0)
            sc.house(
                s + width / 2, side * (front + setback), width, rng.uniform(8.0, 12.0), rng.uniform(5.0, 8.0), side
            )
            if rng.random() < 0.5:
                mat, z0, z1 = ("metal", 0.0, rng.uniform(0.9, 1.5)) if rng.random() < 0.6 else ("foliage", 0.0, 1.6)
                gate = rng.uniform(1.0, width - 3.0)
                sc.rail(s, s + gate, side * (front + 0.1), z0, z1, mat, step=3.0, thick=0.08 if mat == "metal" else 0.7)
                sc.rail(
                    s + gate + 2.5,
                    s + width,
                    side * (front + 0.1),
                    z0,
                    z1,
                    mat,
                    step=3.0,
                    thick=0.08 if mat == "metal" else 0.7,
                )
            if rng.random() < 0.4:
                sc.tree(s + width / 2, side * (front + rng.uniform(2.0, 4.0)))
            s += width + rng.uniform(6.0, 25.0)


def _carpark(sc: _Scene, rng, n_aisles: int, aisle_m: float, spacing: float) -> None:
    w = sc.w
    share = w.config.parked_share
    pad = 14.0
    # The lot's paving, just above the grass.
    x0, x1, y0, y1 = -pad, aisle_m + pad, -spacing / 2 - 6.0, (n_aisles - 1) * spacing + spacing / 2 + 6.0
    sc.mb.add_box(((x0 + x1) / 2, (y0 + y1) / 2, -0.03), (x1 - x0, y1 - y0, 0.04), 0.0, "asphalt")
    bay, depth = 2.6, 5.0
    rows = sorted(
        {r for k in range(n_aisles + 1) for r in (k * spacing - 3.0 - depth / 2, k * spacing + 3.0 + depth / 2)}
    )
    for yc in rows:
        for xc in np.arange(6.0, aisle_m - 6.0, bay):
            if rng.random() < share:
                yaw = np.pi / 2 + (np.pi if rng.random() < 0.5 else 0.0) + rng.normal(0, 0.04)
                length, width = rng.uniform(3.8, 4.9), rng.uniform(1.7, 1.9)
                paint = "car_dark" if rng.random() < 0.5 else "car_light"
                yc_j = yc + rng.normal(0, 0.15)
                sc.boxes.setdefault(paint, []).append((xc, yc_j, 0.6, length, width, 0.8, yaw))
                back = -0.15 * length
                sc.boxes.setdefault("car_glass", []).append(
                    (xc + np.cos(yaw) * back, yc_j + np.sin(yaw) * back, 1.25, 0.55 * length, width - 0.1, 0.5, yaw)
                )
    for k in range(n_aisles - 1):
        for xc in np.arange(10.0, aisle_m - 6.0, 28.0):
            sc.mb.add(cylinder_mesh((xc, k * spacing + spacing / 2), 0.12, 0.0, 9.0, 6), "metal")
    # A supermarket at one end, hedges and trees along the sides.
    sc.mb.add_box((x1 + 25.0, (y0 + y1) / 2, 4.5), (40.0, (y1 - y0) * 0.9, 9.0), 0.0, "facade")
    for yy in (y0 - 1.0, y1 + 1.0):
        sc.mb.add_box(((x0 + x1) / 2, yy, 0.8), (x1 - x0, 1.0, 1.6), 0.0, "foliage")
        for xc in np.arange(x0, x1, 12.0):
            if rng.random() < 0.6:
                trunk, r = rng.uniform(2.2, 3.5), rng.uniform(1.5, 2.8)
                p = (xc, yy + np.sign(yy) * 3.0)
                sc.mb.add(cylinder_mesh(p, 0.2, 0.0, trunk, 6), "bark")
                sc.mb.add(ellipsoid_mesh((p[0], p[1], trunk + 0.7 * r), (r, r, 0.8 * r)), "foliage")
    sc.mb.add_box((x0 - 1.0, (y0 + y1) / 2, 1.0), (0.3, y1 - y0, 2.0), 0.0, "concrete")


def default_length(kind: str, seconds: float, max_speed: float) -> float:
    """A road long enough to drive ``seconds`` at up to ``max_speed`` m/s (with margin)."""
    return 2 * ROAD_MARGIN_M + 300.0 + 1.15 * seconds * max_speed if kind != "carpark" else 120.0 + seconds * 4.5


def build_road(cfg: RoadConfig, length: float, rng: np.random.Generator) -> RoadWorld:
    """The road of ``cfg`` (``length`` metres of centreline), its terrain and scenery."""
    kind = _KINDS[cfg.kind]
    if cfg.kind == "carpark":
        aisle_m, spacing = float(rng.uniform(35.0, 55.0)), 16.0
        n_aisles = max(2, int(np.ceil(length / (aisle_m + np.pi * spacing / 2))))
        s, x, y, yaw = _serpentine(n_aisles, aisle_m, spacing, 0.5)
        turns = np.array([k * (aisle_m + np.pi * spacing / 2) for k in range(n_aisles)])
        node_s = np.r_[turns + aisle_m, turns[1:]]
        stop_s = turns + aisle_m / 2
    else:
        s, x, y, yaw = _centreline(kind, length, rng, kind.sample_m / 2)
        node_s, pos = [], 0.0
        while pos < s[-1]:
            pos += rng.uniform(*kind.segment_m)
            node_s.append(pos)
        node_s = np.array(node_s[:-1])
        stop_s = node_s.copy() if cfg.kind == "suburb" else np.zeros(0)
    z = _profile_z(s, cfg.max_grade, rng)
    ego = np.full(len(s), kind.ego_lanes[0])
    if len(kind.ego_lanes) > 1:  # lane changes: 4-6 s cosine shifts between the ego's lanes
        lane, pos = 0, rng.uniform(150.0, 400.0)
        while pos < s[-1]:
            span = rng.uniform(110.0, 180.0)
            new = 1 - lane
            f = np.clip((s - pos) / span, 0.0, 1.0)
            a, b = kind.ego_lanes[lane], kind.ego_lanes[new]
            ego = np.where(s >= pos, a + (b - a) * (1 - np.cos(np.pi * f)) / 2, ego)
            lane, pos = new, pos + span + rng.uniform(200.0, 700.0)
    world = RoadWorld(
        cfg,
        s,
        x,
        y,
        z,
        yaw,
        np.zeros((0, 3)),
        np.zeros((0, 3), np.int32),
        np.zeros(0, np.int16),
        ego,
        stop_s,
        np.asarray(node_s),
    )
    sc = _Scene(world, rng)
    _terrain(sc, rng)
    if cfg.kind == "carpark":
        _carpark(sc, rng, n_aisles, aisle_m, spacing)
    else:
        _road_surface(sc, kind.paved if cfg.kind != "suburb" else kind.paved + 0.01)
        {"highway": lambda: _highway(sc, rng), "suburb": lambda: _suburb(sc, rng)}.get(
            cfg.kind, lambda: _rural(sc, rng, avenue=cfg.kind == "avenue", fields=cfg.kind == "fields")
        )()
    world.vertices, world.faces, world.materials = sc.build()
    return world


class RoadTraffic(Traffic):
    """Cars in the road's other lanes at their own steady speeds (oncoming, or overtaking the ego)."""

    def __init__(
        self, world: RoadWorld, ego: Trajectory, duration_s: float, rng: np.random.Generator, draw_radius_m=100.0
    ) -> None:
        self.world, self.ego = world, ego
        self._leads = []
        kind = world.kind
        rows = []
        for off, direction in kind.traffic_lanes:
            n = rng.poisson(world.config.traffic_per_km * world.length / 1000.0)
            for _ in range(n):
                speed = rng.uniform(*kind.traffic_speed) * (1.15 if direction > 0 else 1.0)
                truck = rng.random() < (0.2 if world.config.kind == "highway" else 0.05)
                size = (
                    (rng.uniform(10.0, 16.0), 2.5, 3.6)
                    if truck
                    else (rng.uniform(3.8, 4.8), rng.uniform(1.7, 1.9), 0.0)
                )
                rows.append((off, direction, rng.uniform(-0.2, 1.2) * world.length, speed, *size, rng.random() < 0.5))
        self._cars = np.array(rows, float).reshape(-1, 8)
        self.draw_radius_m = draw_radius_m

    def prepare(self, times: np.ndarray) -> None:
        pass

    def boxes_at(self, t: float, sensor_xy: np.ndarray):
        cars = self._cars
        empty = (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, int))
        if not len(cars):
            return empty
        s = cars[:, 2] + cars[:, 1] * cars[:, 3] * t
        on = (s > 5.0) & (s < self.world.length - 5.0)
        x, y, z, yaw = self.world.at(s[on], cars[on, 0])
        yaw = yaw + np.where(cars[on, 1] < 0, np.pi, 0.0)
        d2 = (x - sensor_xy[0]) ** 2 + (y - sensor_xy[1]) ** 2
        near = d2 < self.draw_radius_m**2
        c, x, y, z, yaw = cars[on][near], x[near], y[near], z[near], yaw[near]
        if not len(c):
            return empty
        truck = c[:, 6] > 0
        length, width = c[:, 4], c[:, 5]
        back = -0.15 * length
        body = np.c_[x, y, z + np.where(truck, c[:, 6] / 2 + 0.3, 0.6)]
        body_size = np.c_[length, width, np.where(truck, c[:, 6], 0.8)]
        cabin = np.c_[x + np.cos(yaw) * back, y + np.sin(yaw) * back, z + 1.25][~truck]
        cabin_size = np.c_[0.55 * length, width - 0.1, np.full(len(c), 0.5)][~truck]
        paint = np.where(c[:, 7] > 0, MATERIAL_ID["car_dark"], MATERIAL_ID["car_light"])
        return (
            np.vstack([body, cabin]),
            np.vstack([body_size, cabin_size]),
            np.r_[yaw, yaw[~truck]],
            np.r_[paint, np.full(int((~truck).sum()), MATERIAL_ID["car_glass"])],
        )

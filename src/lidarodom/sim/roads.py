"""Roads outside the town: highway, rural road, tree-lined avenue, open fields, suburb, car park.

Each is one procedural road of its own (a :class:`RoadWorld`): a centreline built
from straights, clothoids and arcs (its heading kept within 75 degrees of the
start, so the road never crosses itself), a height profile with grades (vertical
curves of about a kilometre's radius), the terrain as a height field that follows
the road (embankments and cuttings), the road surface, and the scenery of its kind
(:mod:`lidarodom.sim.road_scenery`).  The ego vehicle drives one lane of it (changing
lanes on the highway) with the speed profile of :mod:`lidarodom.sim.vehicle`; on a
grade it pitches, and its speed is the 3D speed along the road.  Moving cars use the
other lanes (never the ego's, so nobody drives through the ego).  The car park is a
serpentine of aisles between rows of parked cars, joined by tight U-turns.

Everything is seeded: the same seed and configuration give the same road.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from lidarodom.sim.meshes import CAR_LENGTH_M, CAR_WIDTH_M, MATERIAL_ID, car_parts
from lidarodom.sim.path import PathGeometry, _finish
from lidarodom.sim.road_scenery import dress_road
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
    steps: list[float] = []  # curvature per ds
    heading = 0.0
    while len(steps) * ds < length:
        steps += [0.0] * int(rng.uniform(*kind.straight_m) / ds)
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
        steps += prof.tolist()
        heading += float(np.sum(prof) * ds)
    kappa = np.asarray(steps[: int(length / ds) + 1])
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
    layout = (n_aisles, aisle_m, spacing) if cfg.kind == "carpark" else None
    world.vertices, world.faces, world.materials = dress_road(world, rng, carpark_layout=layout)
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
                    else (rng.uniform(*CAR_LENGTH_M), rng.uniform(*CAR_WIDTH_M), 0.0)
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
        car_body, car_cabin = car_parts(c[:, 4], c[:, 5])  # a truck: a body of its own height, no cabin
        length, width, body_height = car_body.size
        body = np.c_[x, y, z + np.where(truck, c[:, 6] / 2 + 0.3, car_body.height)]
        body_size = np.c_[length, width, np.where(truck, c[:, 6], body_height)]
        back = car_cabin.along
        cabin = np.c_[x + np.cos(yaw) * back, y + np.sin(yaw) * back, z + car_cabin.height][~truck]
        cabin_size = np.c_[car_cabin.size[0], car_cabin.size[1], np.full(len(c), car_cabin.size[2])][~truck]
        paint = np.where(c[:, 7] > 0, MATERIAL_ID["car_dark"], MATERIAL_ID["car_light"])
        return (
            np.vstack([body, cabin]),
            np.vstack([body_size, cabin_size]),
            np.r_[yaw, yaw[~truck]],
            np.r_[paint, np.full(int((~truck).sum()), MATERIAL_ID["car_glass"])],
        )

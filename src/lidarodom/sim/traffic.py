"""Moving things: other cars driving the network, a car ahead at traffic stops, pedestrians.

Other cars random-walk the streets of their area with their own speed
profiles (so the ego meets cars ahead, oncoming on two-way streets and
crossing at intersections); they do not react to the ego, which is why the
ones within a few metres of the sensor are not drawn.  When the ego stops
behind traffic, a car stands ahead of it on its own path (a queue at a light:
the ego sees it from out of range as it approaches, and stops 7 m behind it,
centre to centre), moves off a second before the ego and draws away until it
is out of range again, so it never pops in or out in view.  Pedestrians walk
up and down sidewalks or across streets.  Everything is posed at the middle of each sweep and cast as a
small per-scan Embree scene.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from lidarodom.sim.meshes import MATERIAL_ID, boxes_mesh, car_boxes, draw_car
from lidarodom.sim.raycast import RayCaster
from lidarodom.sim.vehicle import DriveStyle, Trajectory, plan_trajectory, random_walk
from lidarodom.sim.world import World

__all__ = ["Traffic", "TrafficConfig"]


class TrafficConfig(BaseModel):
    """How much moves around the ego vehicle."""

    model_config = ConfigDict(extra="forbid")

    cars_area_a: int = Field(30, ge=0)
    cars_area_b: int = Field(20, ge=0)
    pedestrians_area_a: int = Field(80, ge=0)
    pedestrians_area_b: int = Field(25, ge=0)
    lead_cars: bool = Field(True, description="a car ahead when the ego stops behind traffic")
    draw_radius_m: float = Field(100.0, gt=0)
    min_distance_m: float = Field(4.0, ge=0, description="cars closer than this to the sensor are not drawn")
    pedestrian_min_distance_m: float = Field(
        2.5, ge=0, description="pedestrians closer than this to the sensor (inside the ego car's body) are not drawn"
    )


_OTHER_DRIVERS = DriveStyle(
    stop_probability=0.25, traffic_stops_per_km=0.0, turn_weight=1.0, street_speed_kmh=(25.0, 50.0), start_dwell_s=0.0
)
_PULL_OUT_ACCEL = 1.5  # m/s^2
_PULL_OUT_SPEED = 8.0  # m/s
_PULL_OUT_M = 12.0  # length of the manoeuvre from the kerb into the lane
_GONE_AFTER_M = 150.0  # drawn until this far from its parking space
_LEAD_GAP_M = 7.0  # centre to centre behind a standing lead car: ~2.5 m bumper to bumper
_LEAD_HEAD_START_S = 1.0  # the lead car moves off this long before the ego
_LEAD_ACCEL = 2.0  # m/s^2
_LEAD_SPEED = 15.0  # m/s: a little above the ego's 50 km/h, so it draws away
_LEAD_WATCH_S = 120.0  # how long after the stop the lead car may stay in range


class Traffic:
    """All moving objects of one drive (time 0 = start of the drive)."""

    def __init__(
        self, world: World, cfg: TrafficConfig, ego: Trajectory, duration_s: float, rng: np.random.Generator
    ) -> None:
        self.cfg = cfg
        self.ego = ego
        net = world.network
        self.cars: list[tuple[Trajectory, float, float, bool]] = []  # trajectory, length, width, dark
        for area, count in (("A", cfg.cars_area_a), ("B", cfg.cars_area_b)):
            nodes = net.nodes_in(area)
            for _ in range(count):
                head_start = float(rng.uniform(20.0, 80.0))  # already under way at time 0
                route = random_walk(
                    net,
                    int(rng.choice(nodes)),
                    (duration_s + head_start) * 9.0 + 100.0,
                    rng,
                    areas=(area,),
                    turn_weight=1.0,
                )
                traj = plan_trajectory(net, route, _OTHER_DRIVERS, rng)
                traj.t = traj.t - head_start
                length, width, paint = draw_car(rng)
                self.cars.append((traj, length, width, paint == "car_dark"))
        spots = np.array(world.leaving_spots, float).reshape(-1, 4)
        self._spots = spots  # x, y, heading, lateral shift into the lane
        self._t_leave = rng.uniform(0.0, max(duration_s, 1.0), len(spots))
        paths = world.walkways + world.crossings
        n_peds = cfg.pedestrians_area_a + cfg.pedestrians_area_b
        peds = []
        if paths and n_peds:
            area_of = net.area_of_xy(np.array([p[0][0] for p in paths]))
            for area, count in (("A", cfg.pedestrians_area_a), ("B", cfg.pedestrians_area_b)):
                pool = np.flatnonzero(area_of == area)
                for k in rng.choice(pool, size=count) if pool.size else []:
                    p0, p1 = paths[int(k)]
                    peds.append((*p0, *p1, rng.uniform(0.9, 1.6), rng.uniform(0, 2)))
        # Pedestrians as arrays: start xy, end xy, walking speed, phase (in half-laps).
        table = np.array(peds, float).reshape(-1, 6)
        self._ped_p0, self._ped_p1 = table[:, 0:2], table[:, 2:4]
        self._ped_speed, self._ped_phase = table[:, 4], table[:, 5]
        self._ped_len = np.maximum(np.linalg.norm(self._ped_p1 - self._ped_p0, axis=1), 1e-3)
        self._ped_yaw = np.arctan2(*(self._ped_p1 - self._ped_p0).T[::-1])
        self._leads = [self._plan_lead(*stop) for stop in ego.traffic_stops] if cfg.lead_cars else []
        self._car_length = np.array([c[1] for c in self.cars], float)
        self._car_width = np.array([c[2] for c in self.cars], float)
        self._car_dark = np.array([c[3] for c in self.cars], bool)

    def prepare(self, times: np.ndarray) -> None:
        """Pose every car at these times in one go (the mid-sweep times of the drive's frames)."""
        self._times = np.asarray(times, float)
        states = [traj.sample(self._times) for traj, *_ in self.cars]
        self._car_states = np.array([[st["x"], st["y"], st["yaw"]] for st in states]).reshape(
            len(self.cars), 3, len(self._times)
        )

    def _car_poses(self, t: float) -> np.ndarray:
        """(n_cars, 3) x, y, yaw at time t (from :meth:`prepare` when t is one of its times)."""
        times = getattr(self, "_times", None)
        if times is not None and len(times):
            k = int(np.searchsorted(times, t))
            if k < len(times) and times[k] == t:
                return self._car_states[:, :, k]
        tt = np.array([t])
        return np.array(
            [[st["x"][0], st["y"][0], st["yaw"][0]] for st in (traj.sample(tt) for traj, *_ in self.cars)]
        ).reshape(-1, 3)

    def _leaving_cars(self, t: float) -> np.ndarray:
        """(n, 3) x, y, yaw of the parked cars that pull out (parked until their time comes)."""
        tau = np.maximum(t - self._t_leave, 0.0)
        t_acc = _PULL_OUT_SPEED / _PULL_OUT_ACCEL
        d = np.where(
            tau < t_acc, 0.5 * _PULL_OUT_ACCEL * tau**2, 0.5 * _PULL_OUT_SPEED * t_acc + _PULL_OUT_SPEED * (tau - t_acc)
        )
        f = np.clip(d / _PULL_OUT_M, 0.0, 1.0)
        shift = self._spots[:, 3]
        lateral = shift * (1 - np.cos(np.pi * f)) / 2
        slope = np.where(f < 1, shift * np.pi / (2 * _PULL_OUT_M) * np.sin(np.pi * f), 0.0)
        h = self._spots[:, 2]
        x = self._spots[:, 0] + np.cos(h) * d - np.sin(h) * lateral
        y = self._spots[:, 1] + np.sin(h) * d + np.cos(h) * lateral
        keep = d < _GONE_AFTER_M
        return np.c_[x, y, h + np.arctan(slope)][keep]

    def _lead_s(self, s_stand: float, t_go: float, t: np.ndarray) -> np.ndarray:
        """Arc length (on the ego's path) of a lead car standing at ``s_stand`` until ``t_go``."""
        tau = np.maximum(np.asarray(t, float) - t_go, 0.0)
        t_acc = _LEAD_SPEED / _LEAD_ACCEL
        d = np.where(tau < t_acc, 0.5 * _LEAD_ACCEL * tau**2, _LEAD_SPEED * (tau - 0.5 * t_acc))
        # Never closer than the standing gap, whatever the ego does after the stop.
        return np.maximum(s_stand + d, self.ego.sample(t)["s"] + _LEAD_GAP_M)

    def _plan_lead(self, s_stop: float, t0: float, t1: float) -> tuple[float, float, float, float]:
        """(s where it stands, time it moves off, first and last time drawn) for one traffic stop.

        It is drawn from the last moment before the stop at which it was out of range
        until the first moment after it at which it is out of range again (or leaves the
        path), so the ego never sees it appear or vanish.
        """
        s_stand, t_go = s_stop + _LEAD_GAP_M, t1 - _LEAD_HEAD_START_S
        radius = self.cfg.draw_radius_m
        spot = self.ego.state_at_s(np.array([s_stand]))
        before = np.arange(t0, float(self.ego.t[0]) - 0.5, -0.5)
        ego = self.ego.sample(before)
        far = np.hypot(ego["x"] - spot["x"][0], ego["y"] - spot["y"][0]) >= radius
        t_first = float(before[np.argmax(far)]) if far.any() else -np.inf
        after = t1 + np.arange(0.0, _LEAD_WATCH_S, 0.5)
        s_lead = self._lead_s(s_stand, t_go, after)
        lead, ego = self.ego.state_at_s(s_lead), self.ego.sample(after)
        gone = (np.hypot(lead["x"] - ego["x"], lead["y"] - ego["y"]) >= radius) | (s_lead >= self.ego.length)
        t_last = float(after[np.argmax(gone)]) if gone.any() else float(after[-1])
        return s_stand, t_go, t_first, t_last

    def _lead_cars(self, t: float) -> list[tuple[float, float, float]]:
        """(x, y, yaw) of each car ahead of a traffic stop that is in range at time t."""
        poses = []
        for s_stand, t_go, t_first, t_last in self._leads:
            if t_first <= t <= t_last:
                s = self._lead_s(s_stand, t_go, np.array([t]))
                if s[0] < self.ego.length:
                    pose = self.ego.state_at_s(s)
                    poses.append((pose["x"][0], pose["y"][0], pose["yaw"][0]))
        return poses

    def boxes_at(self, t: float, sensor_xy: np.ndarray):
        """Boxes (centres, sizes, yaws, material ids) of everything near the sensor at time t."""
        moving = self._car_poses(t)
        leaving = self._leaving_cars(t)
        leads = np.array(self._lead_cars(t), float).reshape(-1, 3)
        n_l = len(leaving)
        poses = np.concatenate([moving, leaving, leads])
        length = np.r_[self._car_length, np.full(n_l, 4.4), np.full(len(leads), 4.5)]
        width = np.r_[self._car_width, np.full(n_l + len(leads), 1.8)]
        dark = np.r_[self._car_dark, np.ones(n_l, bool), np.zeros(len(leads), bool)]
        d2 = (poses[:, 0] - sensor_xy[0]) ** 2 + (poses[:, 1] - sensor_xy[1]) ** 2
        near = (self.cfg.min_distance_m**2 < d2) & (d2 < self.cfg.draw_radius_m**2)
        centers, sizes, yaws, mats = _car_boxes(poses[near], length[near], width[near], dark[near])
        ped_centers, ped_yaws = self._pedestrians_near(t, sensor_xy)
        n = len(ped_centers)
        return (
            np.vstack([centers, ped_centers]),
            np.vstack([sizes, np.tile((0.45, 0.6, 1.75), (n, 1))]),
            np.r_[yaws, ped_yaws],
            np.r_[mats, np.full(n, MATERIAL_ID["person"])],
        )

    def _pedestrians_near(self, t: float, sensor_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centres (n, 3) and headings (n,) of the pedestrians drawn at time t."""
        u = (self._ped_phase + self._ped_speed * t / self._ped_len) % 2.0
        u = np.where(u < 1.0, u, 2.0 - u)  # up and down the path
        xy = self._ped_p0 + (self._ped_p1 - self._ped_p0) * u[:, None]
        ped_d2 = np.sum((xy - sensor_xy) ** 2, axis=1)
        # Pedestrians do not step aside either: one the ego drives through would enclose a
        # sensor below 1.78 m (the HDL-64E's 1.73 m) and blank the whole scan.  Only those
        # inside the car's body (half its length plus their own size) are hidden.
        near = (ped_d2 > self.cfg.pedestrian_min_distance_m**2) & (ped_d2 < self.cfg.draw_radius_m**2)
        return np.c_[xy[near], np.full(int(near.sum()), 0.9)], self._ped_yaw[near]

    def caster_at(self, t: float, sensor_xy: np.ndarray) -> RayCaster:
        """A small Embree scene of everything that moves, posed at time t."""
        centers, sizes, yaws, mats = self.boxes_at(t, sensor_xy)
        v, f = boxes_mesh(centers, sizes, yaws)
        # Which ray azimuths can reach each object: its angular size as seen from the sensor,
        # widened for the sensor's own motion during the sweep (up to 1.4 m at 50 km/h).
        rel = centers[:, :2] - sensor_xy
        dist = np.maximum(np.hypot(rel[:, 0], rel[:, 1]), 0.1)
        radius = 0.5 * np.hypot(sizes[:, 0], sizes[:, 1]) + 1.5
        half = np.where(radius < dist, np.arcsin(np.minimum(radius / dist, 1.0)), np.pi) + np.radians(1.0)
        windows = np.c_[np.arctan2(rel[:, 1], rel[:, 0]), half]
        return RayCaster(v, f, np.repeat(mats.astype(np.int16), 12), azimuth_windows=windows)


def _car_boxes(poses: np.ndarray, length: np.ndarray, width: np.ndarray, dark: np.ndarray):
    """Body and cabin boxes of cars (x, y, yaw), car by car (:func:`meshes.car_boxes`), with their materials."""
    centres, sizes, yaws = car_boxes(poses, length, width)
    paint = np.where(dark, MATERIAL_ID["car_dark"], MATERIAL_ID["car_light"])
    glass = np.full(len(poses), MATERIAL_ID["car_glass"])
    return centres, sizes, yaws, np.stack([paint, glass], axis=1).reshape(-1).astype(int)

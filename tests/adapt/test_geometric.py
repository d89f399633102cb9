"""The self-supervised geometric loss: motion model, pair geometry, torch loss (lidarodom.adapt.geometric).

Known answers come from a synthetic street (ground, facades at +-8 m, walls ahead and
behind, a pillar with a corner) sampled twice with a fixed seed, so that the two scans
share no point, as two real sweeps do.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from _shared import planar_street
from lidarodom.adapt import geometric as G
from lidarodom.inference.registration import GROUND_NZ
from lidarodom.labels import motion_from_poses

SPEED, YAW_RATE, DT = 10.0, 0.2, 0.1  # 36 km/h, 11.5 deg/s, 10 Hz


def _scan_pair(speed=SPEED, yaw_rate=YAW_RATE, dt=DT, *, n=30_000, noise_m=0.01, seed=0):
    """Scan t-1 (frame t-1 = world) and scan t (frame t), independent samples of the same street."""
    rng = np.random.default_rng(seed)
    prev = planar_street(rng, n) + rng.normal(0, noise_m, (n, 3))
    nxt = G.warp_points(planar_street(rng, n), speed=speed, yaw_rate=yaw_rate, dt=dt) + rng.normal(0, noise_m, (n, 3))
    return prev.astype(np.float32), nxt.astype(np.float32)


@pytest.fixture(scope="module")
def street_pair():
    return _scan_pair()


@pytest.fixture(scope="module")
def street_geometry(street_pair):
    geometry, speed, yaw_rate = G.pair_geometry(*street_pair, speed=SPEED, yaw_rate=YAW_RATE, dt=DT)
    return geometry, speed, yaw_rate


# --- motion model -------------------------------------------------------------------------


def test_planar_motion_is_the_label_convention():
    T = G.planar_motion(SPEED, YAW_RATE, DT)
    assert T.shape == (4, 4)
    np.testing.assert_allclose(np.linalg.norm(T[:3, 3]), SPEED * DT)  # the chord: |d| / dt is the speed
    speed, yaw_rate = motion_from_poses(np.stack([np.eye(4), T]), np.array([0.0, DT]))
    np.testing.assert_allclose([speed[0], yaw_rate[0]], [SPEED, YAW_RATE], rtol=1e-12)
    assert G.planar_motion(np.ones(5), [[0.1], [0.2]], DT).shape == (2, 5, 4, 4)


def test_warp_points_round_trip():
    p = np.random.default_rng(1).uniform(-30, 30, (50, 3))
    q = G.warp_points(p, speed=SPEED, yaw_rate=YAW_RATE, dt=DT)
    back = (G.planar_motion(SPEED, YAW_RATE, DT) @ np.c_[q, np.ones(len(q))].T).T[:, :3]
    np.testing.assert_allclose(back, p, atol=1e-12)
    np.testing.assert_allclose(q[:, 2], p[:, 2])  # planar: heights do not change


def test_forward_motion_moves_static_points_backwards_and_a_left_turn_swings_them_right():
    ahead = np.array([[10.0, 0.0, 0.0]])
    np.testing.assert_allclose(G.warp_points(ahead, speed=10, yaw_rate=0, dt=0.1), [[9.0, 0.0, 0.0]])
    turned = G.warp_points(ahead, speed=0, yaw_rate=np.radians(10), dt=1.0)
    assert turned[0, 1] < 0  # the car turned left (counter-clockwise): what was ahead is now on its right


# --- pair geometry ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "start",
    [(SPEED, YAW_RATE), (0.8 * SPEED, YAW_RATE + np.radians(2)), (1.2 * SPEED, YAW_RATE - np.radians(2))],
    ids=["truth", "20%-low-2deg/s-high", "20%-high-2deg/s-low"],
)
def test_pair_geometry_recovers_the_motion(street_pair, start):
    geometry, speed, yaw_rate = G.pair_geometry(*street_pair, speed=start[0], yaw_rate=start[1], dt=DT)
    assert abs(speed - SPEED) * 3.6 < 0.2  # km/h
    assert abs(np.degrees(yaw_rate - YAW_RATE)) < 0.1  # deg/s
    assert geometry.usable
    assert geometry.rms_residual < 0.03  # m: 1 cm noise on each scan, plus the planes' fit


def test_pair_geometry_fields(street_geometry):
    g, _, _ = street_geometry
    m = len(g.points)
    assert G.MIN_MATCHES <= m <= 1024
    for a in (g.points, g.targets, g.normals):
        assert a.shape == (m, 3) and a.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(g.normals, axis=1), 1.0, atol=1e-5)
    assert g.dt == DT and 0.9 < g.inlier_fraction <= 1.0
    ground = np.abs(g.normals[:, 2]) > GROUND_NZ
    assert 0.0 < ground.mean() <= 0.2 + 1e-9  # the default cap: the facades keep the forward motion observable
    with pytest.raises(AttributeError):
        g.dt = 1.0  # frozen


def test_pair_geometry_is_deterministic_and_honours_its_options(street_pair):
    kwargs = dict(speed=SPEED, yaw_rate=YAW_RATE, dt=DT, max_points=256, ground_share=0.0, seed=3)
    a, b = G.pair_geometry(*street_pair, **kwargs), G.pair_geometry(*street_pair, **kwargs)
    np.testing.assert_array_equal(a[0].points, b[0].points)
    assert a[1:] == b[1:]
    assert len(a[0].points) == 256
    assert not (np.abs(a[0].normals[:, 2]) > GROUND_NZ).any()
    other = G.pair_geometry(*street_pair, **{**kwargs, "seed": 4})[0]
    assert not np.array_equal(other.points, a[0].points)


def test_too_few_matches_is_flagged_not_raised(street_pair):
    prev, nxt = street_pair
    far = nxt + np.array([0.0, 200.0, 0.0], dtype=np.float32)  # beyond the sensor's range: nothing overlaps
    for pair in ((prev[:20], nxt), (prev, far), (prev, nxt[:5])):
        g, speed, yaw_rate = G.pair_geometry(*pair, speed=8.0, yaw_rate=0.1, dt=DT)
        assert g.inlier_fraction < G.MIN_INLIER_FRACTION and not g.usable
        assert (speed, yaw_rate) == (8.0, 0.1)  # left at the start


def test_non_finite_points_are_dropped(street_pair):
    prev, nxt = street_pair
    bad = np.concatenate([prev, np.full((10, 3), np.nan, dtype=np.float32)])
    _, speed, _ = G.pair_geometry(bad, nxt, speed=SPEED, yaw_rate=YAW_RATE, dt=DT)
    assert abs(speed - SPEED) * 3.6 < 0.2


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(points_prev=np.zeros((10, 2))), "points_prev"),
        (dict(points_next=np.zeros(30)), "points_next"),
        (dict(dt=0.0), "dt"),
        (dict(speed=float("nan")), "speed"),
        (dict(iterations=0), "iterations"),
        (dict(max_points=5), "max_points"),
        (dict(normal_neighbours=2), "normal_neighbours"),
        (dict(ground_share=1.5), "ground_share"),
        (dict(voxel_m=-0.1), "voxel_m"),
    ],
)
def test_pair_geometry_shape_and_option_errors(street_pair, change, message):
    kwargs = dict(points_prev=street_pair[0], points_next=street_pair[1], speed=SPEED, yaw_rate=YAW_RATE, dt=DT)
    kwargs.update(change)
    with pytest.raises(ValueError, match=message):
        G.pair_geometry(kwargs.pop("points_prev"), kwargs.pop("points_next"), **kwargs)


# --- torch loss ---------------------------------------------------------------------------


def _batch(geometries, max_points=1024):
    return G.stack_geometries(geometries, max_points=max_points)


def _loss(batch, speed, yaw_rate, **kw):
    return G.point_to_plane_loss(
        batch["points"], batch["targets"], batch["normals"], batch["mask"], speed, yaw_rate, batch["dt"], **kw
    )


def test_loss_is_least_at_the_truth_on_a_grid(street_geometry):
    batch = _batch([street_geometry[0]])
    speeds = SPEED + np.linspace(-1.0, 1.0, 21)  # steps of 0.1 m/s
    yaw_rates = YAW_RATE + np.radians(np.linspace(-2.0, 2.0, 21))  # steps of 0.2 deg/s
    vv, ww = np.meshgrid(speeds, yaw_rates, indexing="ij")
    n = vv.size
    grid = {k: v.expand(n, *v.shape[1:]) for k, v in batch.items()}
    losses = _loss(grid, torch.tensor(vv.ravel(), dtype=torch.float32), torch.tensor(ww.ravel(), dtype=torch.float32))
    i, j = np.unravel_index(int(torch.argmin(losses)), vv.shape)
    assert abs(speeds[i] - SPEED) <= 0.1 + 1e-9 and abs(np.degrees(yaw_rates[j] - YAW_RATE)) <= 0.2 + 1e-9


def test_loss_gradient_points_toward_the_truth(street_geometry):
    batch = _batch([street_geometry[0]] * 4)
    speed = torch.tensor([SPEED + 1.0, SPEED - 1.0, SPEED, SPEED], requires_grad=True)
    yaw_rate = torch.tensor([YAW_RATE, YAW_RATE, YAW_RATE + 0.05, YAW_RATE - 0.05], requires_grad=True)
    _loss(batch, speed, yaw_rate).sum().backward()
    assert speed.grad[0] > 0 and speed.grad[1] < 0  # descending moves the speed back to the truth
    assert yaw_rate.grad[2] > 0 and yaw_rate.grad[3] < 0


def test_padding_is_ignored(street_geometry):
    g = street_geometry[0]
    small = G.PairGeometry(g.points[:100], g.targets[:100], g.normals[:100], g.dt, 1.0, 0.0)
    alone = _loss(_batch([small], max_points=100), torch.tensor([SPEED + 0.5]), torch.tensor([YAW_RATE]))
    batch = _batch([g, small])
    for key in ("points", "targets", "normals"):
        batch[key][1, 100:] = float("nan")  # whatever the padding holds
    speed = torch.tensor([SPEED + 0.5] * 2, requires_grad=True)
    both = _loss(batch, speed, torch.tensor([YAW_RATE] * 2))
    both.sum().backward()
    torch.testing.assert_close(both[1], alone[0])
    assert torch.isfinite(speed.grad).all()
    assert batch["mask"].sum(dim=1).tolist() == [len(g.points), 100]


def test_an_empty_pair_gives_zero_loss_and_finite_gradients(street_geometry):
    empty = G.pair_geometry(np.zeros((5, 3)), np.zeros((5, 3)), speed=1.0, yaw_rate=0.0, dt=DT)[0]
    batch = _batch([empty, street_geometry[0]])
    speed = torch.tensor([SPEED, SPEED], requires_grad=True)
    losses = _loss(batch, speed, torch.tensor([YAW_RATE, YAW_RATE]))
    losses.sum().backward()
    assert losses[0] == 0 and torch.isfinite(speed.grad).all()


def test_stack_geometries_pads_and_truncates(street_geometry):
    g = street_geometry[0]
    batch = _batch([g], max_points=64)
    assert batch["points"].shape == (1, 64, 3) and bool(batch["mask"].all())
    torch.testing.assert_close(batch["points"][0], torch.from_numpy(g.points[:64]))
    assert batch["dt"].dtype == torch.float32 and batch["mask"].dtype == torch.bool
    with pytest.raises(ValueError, match="max_points"):
        G.stack_geometries([g], max_points=0)


def test_loss_shape_errors(street_geometry):
    batch = _batch([street_geometry[0]])
    v, w = torch.tensor([SPEED]), torch.tensor([YAW_RATE])
    with pytest.raises(ValueError, match="points"):
        G.point_to_plane_loss(batch["points"][0], batch["targets"], batch["normals"], batch["mask"], v, w, batch["dt"])
    with pytest.raises(ValueError, match="normals"):
        G.point_to_plane_loss(
            batch["points"], batch["targets"], batch["normals"][:, :5], batch["mask"], v, w, batch["dt"]
        )
    with pytest.raises(ValueError, match="mask"):
        G.point_to_plane_loss(
            batch["points"], batch["targets"], batch["normals"], batch["mask"].float(), v, w, batch["dt"]
        )
    with pytest.raises(ValueError, match="speed"):
        G.point_to_plane_loss(batch["points"], batch["targets"], batch["normals"], batch["mask"], v[0], w, batch["dt"])
    with pytest.raises(ValueError, match="scale_m"):
        _loss(batch, v, w, scale_m=0.0)


# --- a simulated pair ---------------------------------------------------------------------


@pytest.mark.slow
def test_a_simulated_vlp16_pair_from_a_20_percent_low_start():
    pytest.importorskip("embreex", reason="the simulator needs the [sim] extra")
    from lidarodom.sim import DriveConfig, DriveStyle, SimConfig, Simulation

    # The straight, constant-speed stretch of tests/evaluation/test_kiss_simulated.py
    style = DriveStyle(turn_weight=0.05, stop_probability=0.0, traffic_stops_per_km=0.0, street_speed_kmh=(36.0, 36.0))
    drive = DriveConfig(sequence="00", n_frames=2, areas="A", skip_s=18.5, style=style)
    frames = list(Simulation(SimConfig(seed=3, sensor="vlp16", drives=[drive])).iter_frames(0))
    times = np.array([f.time_s for f in frames])
    speed, yaw_rate = motion_from_poses(np.stack([f.T_world_lidar for f in frames]), times)
    dt = float(np.diff(times)[0])
    g, v, w = G.pair_geometry(
        frames[0].points, frames[1].points, speed=0.8 * speed[0], yaw_rate=yaw_rate[0] + np.radians(2), dt=dt
    )
    assert g.usable
    assert abs(v - speed[0]) * 3.6 < 1.0  # km/h; the sweeps' motion distortion is in this
    assert abs(np.degrees(w - yaw_rate[0])) < 0.3  # deg/s

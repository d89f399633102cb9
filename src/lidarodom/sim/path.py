"""Driveable paths over the street network: lanes, fillets at corners, roundabouts.

A route is a list of nodes.  Each street is driven along a lane line (left
offset from the centreline), corners are circular fillets between the lane
lines, roundabouts are entered and left through fillets tangent to the
circulating circle (driven counter-clockwise, right-hand traffic), and lane
changes are smooth lateral shifts.  The polyline is finally smoothed with a
Gaussian of a metre or so, which turns curvature steps into short clothoid-like
transitions, as a driver steers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lidarodom.sim.streets import StreetNetwork

__all__ = ["ROUNDABOUT_RADIUS_M", "PathGeometry", "build_path"]

ROUNDABOUT_RADIUS_M = 10.0  # circulating (driven) radius
ROUNDABOUT_FILLET_M = 12.0
_SAMPLE_M = 0.5
_LANE_CHANGE_M = 35.0


@dataclass
class PathGeometry:
    """A smooth planar path sampled every ``ds`` metres."""

    s: np.ndarray  # arc length (M,)
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray  # unwrapped heading, rad
    kappa: np.ndarray  # curvature, 1/m (positive: left)
    stop_s: np.ndarray  # arc lengths of intersection stop lines (candidates for stops)
    node_s: np.ndarray  # arc length at which each route node is passed


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _left(u: np.ndarray) -> np.ndarray:
    return np.array([-u[1], u[0]])


def _arc(center, p_from, p_to, ccw: bool) -> np.ndarray:
    """Points along a circular arc from p_from to p_to about center."""
    r = np.linalg.norm(p_from - center)
    a0 = np.arctan2(*(p_from - center)[::-1])
    a1 = np.arctan2(*(p_to - center)[::-1])
    sweep = (a1 - a0) % (2 * np.pi) if ccw else -((a0 - a1) % (2 * np.pi))
    n = max(2, int(abs(sweep) * r / _SAMPLE_M) + 1)
    a = a0 + np.linspace(0.0, sweep, n)
    return center + r * np.c_[np.cos(a), np.sin(a)]


def _line_intersection(p, u, q, w) -> np.ndarray | None:
    den = u[0] * w[1] - u[1] * w[0]
    if abs(den) < 1e-6:
        return None
    t = ((q[0] - p[0]) * w[1] - (q[1] - p[1]) * w[0]) / den
    return p + t * u


def _corner(node_xy, u_in, off_in, u_out, off_out, radius) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fillet from the incoming lane line to the outgoing one: (entry point, arc points, exit point)."""
    p_in = node_xy + _left(u_in) * off_in
    p_out = node_xy + _left(u_out) * off_out
    x = _line_intersection(p_in, u_in, p_out, u_out)
    turn = np.arctan2(u_in[0] * u_out[1] - u_in[1] * u_out[0], u_in @ u_out)
    if x is None or abs(turn) < np.radians(8):
        # Nearly straight through: a short blend between the two lane lines.
        a = p_in - u_in * 4.0
        b = p_out + u_out * 4.0
        return a, np.array([a, b]), b
    tangent = radius * np.tan(abs(turn) / 2)
    a = x - u_in * tangent
    b = x + u_out * tangent
    center = a + _left(u_in) * radius * np.sign(turn)
    return a, _arc(center, a, b, ccw=turn > 0), b


def _roundabout(node_xy, u_in, off_in, u_out, off_out) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Enter through a right-hand fillet, circle counter-clockwise, leave through another."""
    rc, rf = ROUNDABOUT_RADIUS_M, ROUNDABOUT_FILLET_M
    right_in, right_out = -_left(u_in), -_left(u_out)
    d_in, d_out = -off_in, -off_out  # distance to the right of the centreline
    f_in = node_xy + right_in * (d_in + rf) - u_in * np.sqrt((rc + rf) ** 2 - (d_in + rf) ** 2)
    f_out = node_xy + right_out * (d_out + rf) + u_out * np.sqrt((rc + rf) ** 2 - (d_out + rf) ** 2)
    p1 = f_in - right_in * rf
    q1 = node_xy + (f_in - node_xy) * rc / (rc + rf)
    q2 = node_xy + (f_out - node_xy) * rc / (rc + rf)
    p2 = f_out - right_out * rf
    pts = np.vstack(
        [_arc(f_in, p1, q1, ccw=False), _arc(node_xy, q1, q2, ccw=True)[1:], _arc(f_out, q2, p2, ccw=False)[1:]]
    )
    return p1, pts, p2


def _choose_lanes(net: StreetNetwork, route: list[int], rng: np.random.Generator):
    """Lane (left offset) at the start and end of every street of the route."""
    n_edges = len(route) - 1
    starts, ends = [0.0] * n_edges, [0.0] * n_edges
    for k in range(n_edges):
        lanes = net.lane_offsets(net.edge_between(route[k], route[k + 1]))
        if len(lanes) == 1:
            starts[k] = ends[k] = lanes[0]
            continue
        ends[k] = lanes[int(rng.integers(len(lanes)))]
        if k + 2 < len(route):
            node = route[k + 1]
            u_in = _unit(net.xy[route[k + 1]] - net.xy[route[k]])
            u_out = _unit(net.xy[route[k + 2]] - net.xy[node])
            cross = u_in[0] * u_out[1] - u_in[1] * u_out[0]
            if net.node_kind[node] == "roundabout" or cross < -0.3:
                ends[k] = min(lanes)  # right lane before a right turn or a roundabout
            elif cross > 0.3:
                ends[k] = max(lanes)  # left lane before a left turn
        starts[k] = ends[k] if rng.random() < 0.6 else lanes[int(rng.integers(len(lanes)))]
    return starts, ends


def _street_points(a_xy, u, s0, s1, off0, off1, rng) -> np.ndarray:
    """Lane line from s0 to s1 along a street, with a smooth lane change if off0 != off1."""
    length = s1 - s0
    n = max(2, int(length / _SAMPLE_M) + 1)
    s = np.linspace(s0, s1, n)
    off = np.full(n, off0)
    if off1 != off0 and length > 1.0:
        span = min(_LANE_CHANGE_M, 0.8 * length)
        start = s0 + rng.uniform(0.1, 0.9) * (length - span)
        f = np.clip((s - start) / span, 0.0, 1.0)
        off = off0 + (off1 - off0) * (1 - np.cos(np.pi * f)) / 2
    return a_xy + np.outer(s, u) + np.outer(off, _left(u))


def _corner_radius(net: StreetNetwork, node: int, turn_left: bool, rng) -> float:
    if net.node_kind[node] == "bend":
        return float(rng.uniform(25.0, 40.0))
    # Right turns hug the kerb; left turns from the left lane can swing wider.
    return float(rng.uniform(7.0, 10.0) if not turn_left else rng.uniform(9.0, 14.0))


def _fitting_radius(radius: float, u_in, u_out, length_in: float, length_out: float) -> float:
    """The fillet radius, shrunk so that its tangents take at most 40 % of either street.

    Without this a short street between two bends (the tiny town's link road)
    gets overlapping fillets and the path folds back on itself: a spin on the spot.
    """
    turn = abs(np.arctan2(u_in[0] * u_out[1] - u_in[1] * u_out[0], u_in @ u_out))
    if turn < np.radians(8):
        return radius
    return min(radius, 0.4 * min(length_in, length_out) / np.tan(turn / 2))


def build_path(
    net: StreetNetwork, route: list[int], rng: np.random.Generator, ds: float = 0.25, smooth_m: float = 1.2
) -> PathGeometry:
    """Geometry of driving ``route`` (a node list, consecutive nodes joined by streets)."""
    if len(route) < 2:
        raise ValueError("a route needs at least two nodes")
    starts, ends = _choose_lanes(net, route, rng)
    pieces: list[np.ndarray] = []
    stop_idx, node_idx = [], [0]  # indices into the raw polyline
    n_raw = 0
    a_xy = net.xy[route[0]]
    u = _unit(net.xy[route[1]] - a_xy)
    s_begin = 0.0
    for k in range(len(route) - 1):
        a_xy, b_xy = net.xy[route[k]], net.xy[route[k + 1]]
        u = _unit(b_xy - a_xy)
        length = float(np.linalg.norm(b_xy - a_xy))
        if k + 2 < len(route):
            node = route[k + 1]
            w = _unit(net.xy[route[k + 2]] - b_xy)
            if net.node_kind[node] == "roundabout":
                entry, pts, exit_ = _roundabout(b_xy, u, ends[k], w, starts[k + 1])
            else:
                cross = u[0] * w[1] - u[1] * w[0]
                radius = _fitting_radius(
                    _corner_radius(net, node, cross > 0, rng),
                    u,
                    w,
                    length,
                    float(np.linalg.norm(net.xy[route[k + 2]] - b_xy)),
                )
                entry, pts, exit_ = _corner(b_xy, u, ends[k], w, starts[k + 1], radius)
            s_end = float((entry - a_xy) @ u)
        else:
            pts, exit_, s_end = None, None, length
        s_end = max(s_end, s_begin + 1.0)
        pieces.append(_street_points(a_xy, u, s_begin, s_end, starts[k], ends[k], rng))
        n_raw += len(pieces[-1])
        stop_idx.append(max(n_raw - 1 - int(3.0 / _SAMPLE_M), 0))  # stop line 3 m before the corner
        if pts is not None:
            pieces.append(pts)
            node_idx.append(n_raw + len(pts) // 2)
            n_raw += len(pts)
            s_begin = float((exit_ - b_xy) @ w)
    node_idx.append(n_raw - 1)
    return _finish(np.vstack(pieces), ds, smooth_m, np.array(stop_idx[:-1]), np.array(node_idx))


def _finish(raw: np.ndarray, ds: float, smooth_m: float, stop_idx, node_idx) -> PathGeometry:
    s_raw = np.r_[0.0, np.cumsum(np.hypot(*np.diff(raw, axis=0).T))]
    s = np.arange(0.0, s_raw[-1], ds)
    x, y = np.interp(s, s_raw, raw[:, 0]), np.interp(s, s_raw, raw[:, 1])
    half = int(3 * smooth_m / ds)
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) * ds / smooth_m) ** 2)
    kernel /= kernel.sum()
    x = np.convolve(np.pad(x, half, mode="reflect", reflect_type="odd"), kernel, "valid")
    y = np.convolve(np.pad(y, half, mode="reflect", reflect_type="odd"), kernel, "valid")
    # Re-parametrise by true arc length after smoothing (corners got slightly shorter).
    s = np.r_[0.0, np.cumsum(np.hypot(np.diff(x), np.diff(y)))]
    yaw = np.unwrap(np.arctan2(np.gradient(y), np.gradient(x)))
    kappa = np.gradient(yaw, s)

    # Smoothing moves points along the path by far less than a sample, so the raw
    # arc length maps to the smoothed one through the sample index.
    def to_s(idx):
        i = np.clip(np.round(s_raw[np.asarray(idx, int)] / ds).astype(int), 0, len(s) - 1)
        return s[i]

    stop_s = to_s(stop_idx) if len(stop_idx) else np.zeros(0)
    node_s = to_s(node_idx)
    return PathGeometry(s=s, x=x, y=y, yaw=yaw, kappa=kappa, stop_s=stop_s, node_s=node_s)

"""The static town: ground, kerbs, buildings, parked cars and street furniture, as triangles.

Geometry follows the street network (:mod:`lidarodom.sim.network`): every
street side gets a row of parked cars (with gaps, none near corners), a
sidewalk with trees, lamps, signs and benches, and buildings behind it in the
style of its area: continuous facades with small setbacks, doors and recesses
in area A ("urban"); detached houses behind fences and hedges, and industrial
halls far back from the road in area B ("suburban").  Open cells become a
paved square (A) or a sparse parking lot (B); the link road runs through open
land.  Everything is seeded, so the same seed gives the same town.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lidarodom.sim.meshes import MeshBuilder, cylinder_mesh, ellipsoid_mesh, prism_mesh
from lidarodom.sim.network import StreetNetwork, TownConfig, build_network

__all__ = ["CAR_SIZE", "World", "add_car", "build_world"]

KERB_HEIGHT_M = 0.15
SIDEWALK_M = 3.0
CAR_SIZE = (4.4, 1.8)  # nominal length, width


@dataclass
class World:
    """The town: its network and its static triangle mesh."""

    network: StreetNetwork
    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int32
    materials: np.ndarray  # (F,) int16
    footprints: list[np.ndarray] = field(default_factory=list)  # building outlines, for the preview
    walkways: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)  # pedestrian paths
    crossings: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)  # across streets
    # Parking spaces whose car pulls out during a drive (drawn by the traffic, not in the mesh):
    # (x, y, travel heading, parking offset, lane offset) in the street's travel frame.
    leaving_spots: list[tuple[float, float, float, float]] = field(default_factory=list)

    @property
    def n_triangles(self) -> int:
        return len(self.faces)


@dataclass
class _Frame2D:
    """Street-local coordinates: origin at node a, u along the street, n to its left."""

    origin: np.ndarray
    u: np.ndarray

    @property
    def n(self) -> np.ndarray:
        return np.array([-self.u[1], self.u[0]])

    @property
    def yaw(self) -> float:
        return float(np.arctan2(self.u[1], self.u[0]))

    def xy(self, s, off) -> np.ndarray:
        return self.origin + self.u * s + self.n * off


def add_car(mb: MeshBuilder, xy, yaw: float, rng, length=None, width=None) -> None:
    """A car as body + cabin boxes (what 16 beams resolve of a car)."""
    length = length or rng.uniform(3.8, 4.8)
    width = width or rng.uniform(1.7, 1.9)
    paint = "car_dark" if rng.random() < 0.5 else "car_light"
    mb.add_box((xy[0], xy[1], 0.6), (length, width, 0.8), yaw, paint)
    c, s = np.cos(yaw), np.sin(yaw)
    back = -0.15 * length
    mb.add_box((xy[0] + c * back, xy[1] + s * back, 1.25), (0.55 * length, width - 0.1, 0.5), yaw, "car_glass")


def _tree(mb: MeshBuilder, xy, rng) -> None:
    trunk_h = rng.uniform(2.2, 3.5)
    mb.add(cylinder_mesh(xy, rng.uniform(0.12, 0.25), 0.0, trunk_h, sides=6), "bark")
    r = rng.uniform(1.4, 2.8)
    mb.add(ellipsoid_mesh((xy[0], xy[1], trunk_h + 0.7 * r), (r, r, 0.8 * r)), "foliage")


def _lamp(mb: MeshBuilder, f: _Frame2D, s, off, side, rng) -> None:
    xy = f.xy(s, off)
    h = rng.uniform(6.5, 9.0)
    mb.add(cylinder_mesh(xy, 0.09, 0.0, h, sides=6), "metal")
    arm = f.xy(s, off - side * 0.9)
    mb.add_box((arm[0], arm[1], h - 0.1), (0.3, 1.8, 0.15), f.yaw, "metal")


def _sign(mb: MeshBuilder, f: _Frame2D, s, off) -> None:
    xy = f.xy(s, off)
    mb.add(cylinder_mesh(xy, 0.04, 0.0, 2.6, sides=4), "metal")
    mb.add_box((xy[0], xy[1], 2.6), (0.05, 0.65, 0.65), f.yaw, "sign")


def _bench(mb: MeshBuilder, f: _Frame2D, s, off) -> None:
    xy = f.xy(s, off)
    mb.add_box((xy[0], xy[1], 0.42), (1.8, 0.5, 0.08), f.yaw, "wood")
    mb.add_box((xy[0], xy[1], 0.2), (1.6, 0.1, 0.4), f.yaw, "metal")


def _bus_stop(mb: MeshBuilder, f: _Frame2D, s, off, side) -> None:
    back = f.xy(s, off + side * 0.7)
    mb.add_box((back[0], back[1], 1.3), (4.0, 0.05, 2.2), f.yaw, "glass")
    roof = f.xy(s, off)
    mb.add_box((roof[0], roof[1], 2.5), (4.2, 1.6, 0.1), f.yaw, "metal")
    for ds in (-2.0, 2.0):
        p = f.xy(s + ds, off)
        mb.add_box((p[0], p[1], 1.3), (0.05, 1.4, 2.2), f.yaw, "glass")


def _fits(world: World, f: _Frame2D, s0, s1, off0, off1) -> bool:
    """True when a footprint keeps clear of every street and its sidewalks (and of roundabouts).

    Corner buildings of one street would otherwise poke into the cross street,
    which meets at 70-110 degrees rather than square.
    """
    net = world.network
    if not hasattr(world, "_segments"):
        a = net.xy[[e[0] for e in net.edges]]
        b = net.xy[[e[1] for e in net.edges]]
        world._segments = (
            a,
            b - a,
            np.array(net.edge_half_width) + SIDEWALK_M - 0.05,
            net.xy[[n for n, k in enumerate(net.node_kind) if k == "roundabout"]],
        )
    a, ab, clearance, rb = world._segments
    ss = np.array([s0, (s0 + s1) / 2, s1])
    oo = np.array([off0, (off0 + off1) / 2, off1])
    pts = np.array([f.xy(si, oi) for si in ss for oi in oo])  # corners, side midpoints, centre
    t = np.clip(np.einsum("kej,ej->ke", pts[:, None, :] - a[None], ab) / np.einsum("ej,ej->e", ab, ab), 0, 1)
    d = np.linalg.norm(pts[:, None, :] - (a[None] + t[..., None] * ab[None]), axis=2)
    if np.any(d < clearance[None, :]):
        return False
    return not (len(rb) and np.any(np.linalg.norm(pts[:, None, :] - rb[None], axis=2) < 24.0))


def _urban_facades(mb, world, f, s0, s1, front, side, rng) -> None:
    """Continuous facades: buildings of varied width/height, recessed doors and shop fronts."""
    s = s0
    while s < s1 - 6.0:
        width = min(rng.uniform(8.0, 24.0), s1 - s)
        setback = rng.uniform(0.0, 1.5) if rng.random() > 0.1 else rng.uniform(3.0, 6.0)
        height, depth = rng.uniform(9.0, 21.0), rng.uniform(10.0, 16.0)
        base = front + side * setback
        while width >= 6.0 and not _fits(world, f, s, s + width, base, base + side * depth):
            width *= 0.75  # a narrower building may still fit beside the cross street
        if width < 6.0:
            s += 2.0  # not here: try a little further along
            continue
        _box_along(mb, world, f, s, s + width, base + side * 1.0, base + side * depth, 0.0, height, "facade")
        x = s
        while x < s + width - 0.5:  # ground-floor front: piers, shop windows, door recesses
            w = min(rng.uniform(1.5, 5.0), s + width - x)
            recess = rng.choice([0.0, 0.4, 1.0], p=[0.55, 0.25, 0.2])
            if recess < 1.0:
                mat = "facade" if recess == 0.0 else "glass"
                _box_along(mb, None, f, x, x + w, base + side * recess, base + side * 1.0, 0.0, 3.2, mat)
            else:
                _box_along(
                    mb,
                    None,
                    f,
                    x + w / 2 - 0.8,
                    x + w / 2 + 0.8,
                    base + side * 0.95,
                    base + side * 1.0,
                    0.0,
                    2.2,
                    "door",
                )
            _box_along(mb, None, f, x, x + w, base, base + side * 1.0, 3.2, height, "facade")
            x += w
        s += width
        if rng.random() < 0.15:
            s += rng.uniform(2.0, 8.0)  # a gap between buildings (an alley, a gate)


def _suburban_lots(mb, world, f, s0, s1, front, side, rng) -> None:
    """Detached houses behind fences or hedges; now and then an industrial hall far back."""
    if rng.random() < 0.25:
        setback = rng.uniform(10.0, 20.0)
        near, far = front + side * setback, front + side * (setback + 25)
        for margin in (10.0, 18.0, 28.0):  # as long as it stays clear of the cross streets
            if s1 - s0 - 2 * margin > 20.0 and _fits(world, f, s0 + margin, s1 - margin, near, far):
                _box_along(mb, world, f, s0 + margin, s1 - margin, near, far, 0.0, rng.uniform(7.0, 10.0), "concrete")
                break
        return
    s = s0
    while s < s1 - 8.0:
        width = min(rng.uniform(9.0, 15.0), s1 - s)
        setback, depth = rng.uniform(4.0, 9.0), rng.uniform(8.0, 12.0)
        if not _fits(world, f, s + 1.5, s + width - 1.5, front + side * setback, front + side * (setback + depth)):
            s += 3.0
            continue
        _box_along(
            mb,
            world,
            f,
            s + 1.5,
            s + width - 1.5,
            front + side * setback,
            front + side * (setback + depth),
            0.0,
            rng.uniform(5.0, 8.0),
            "facade",
        )
        if rng.random() < 0.6:  # fence with a gate gap
            gate = rng.uniform(s + 1.0, s + width - 3.0)
            for a, b in ((s, gate), (gate + 2.5, s + width)):
                if b - a > 0.3:
                    _box_along(
                        mb,
                        None,
                        f,
                        a,
                        b,
                        front + side * 0.1,
                        front + side * 0.15,
                        KERB_HEIGHT_M,
                        rng.uniform(0.9, 1.6),
                        "metal",
                    )
        elif rng.random() < 0.5:
            _box_along(
                mb,
                None,
                f,
                s,
                s + width,
                front + side * 0.2,
                front + side * 1.0,
                KERB_HEIGHT_M,
                rng.uniform(1.2, 1.9),
                "foliage",
            )
        if rng.random() < 0.4:
            _tree(mb, f.xy(s + width / 2, front + side * rng.uniform(2.0, 3.5)), rng)
        s += width + rng.uniform(0.0, 3.0)


def _box_along(mb, world, f: _Frame2D, s0, s1, off0, off1, z0, z1, material) -> None:
    """A box spanning [s0, s1] along the street and [off0, off1] across it."""
    c = f.xy((s0 + s1) / 2, (off0 + off1) / 2)
    mb.add_box((c[0], c[1], (z0 + z1) / 2), (abs(s1 - s0), abs(off1 - off0), z1 - z0), f.yaw, material)
    if world is not None:
        world.footprints.append(np.array([f.xy(s0, off0), f.xy(s1, off0), f.xy(s1, off1), f.xy(s0, off1)]))


def _parked_cars(mb, f: _Frame2D, s0, s1, off, occupancy, rng, leaving=None) -> None:
    """A row of parked cars; with ``leaving`` = (world, travel sign, lane offset), a few spaces
    are handed to the traffic as cars that will pull out."""
    s = s0
    while s < s1 - 5.0:
        length = rng.uniform(3.8, 4.8)
        if leaving is not None and rng.random() < 0.04:
            world, sign, lane = leaving
            xy = f.xy(s + length / 2, off)
            heading = f.yaw + (0.0 if sign > 0 else np.pi)
            # Offsets as seen in the direction of travel (left positive).
            world.leaving_spots.append((float(xy[0]), float(xy[1]), float(heading), float(sign * (lane - off))))
        elif rng.random() < occupancy:
            yaw = f.yaw + rng.normal(0, 0.03) + (np.pi if rng.random() < 0.1 else 0.0)
            add_car(mb, f.xy(s + length / 2, off + rng.normal(0, 0.12)), yaw, rng, length=length)
        s += length + rng.uniform(0.6, 1.6)
        if rng.random() < 0.08:
            s += rng.uniform(4.0, 10.0)  # a driveway or loading zone


def _street_side(mb, world, net, e, side, cell_kind, rng) -> None:
    """Everything on one side (side = +1 left, -1 right of a -> b) of street e."""
    a, b = net.edges[e]
    f = _Frame2D(net.xy[a], (net.xy[b] - net.xy[a]) / np.linalg.norm(net.xy[b] - net.xy[a]))
    length = float(np.linalg.norm(net.xy[b] - net.xy[a]))
    hw = net.edge_half_width[e]
    urban = net.edge_area[e] == "A"

    def margin(node):
        return 24.0 if net.node_kind[node] == "roundabout" else hw + 8.0

    m0, m1 = margin(a), length - margin(b)
    if net.edge_area[e] == "L" or cell_kind == "edge":
        _open_land(mb, f, length, hw, side, rng)
        return
    if m1 - m0 > 6.0:
        # Cars pull out into the nearest lane, in a legal direction of travel.
        if net.edge_two_way[e]:
            sign, lane = -side, side * 0.32 * hw
        else:
            sign, lane = (1 if net.edge_forward[e] else -1), side * 1.6
        _parked_cars(mb, f, m0, m1, side * (hw - 1.1), 0.8 if urban else 0.45, rng, leaving=(world, sign, lane))
    kerb = side * (hw + 0.5)
    for s in np.arange(m0, m1, rng.uniform(8.0, 14.0) if urban else 17.0):
        if rng.random() < (0.75 if urban else 0.3):
            _tree(mb, f.xy(s + rng.uniform(-1, 1), side * (hw + 0.9)), rng)
    for s in np.arange(m0 + 3.0, m1, rng.uniform(25.0, 35.0)):
        _lamp(mb, f, s, kerb, side, rng)
    if rng.random() < 0.5:
        _sign(mb, f, length - margin(b) + 3.0, side * (hw + 0.4))
    if urban and rng.random() < 0.3:
        _bench(mb, f, rng.uniform(m0, max(m1, m0 + 1)), side * (hw + SIDEWALK_M - 0.6))
    if rng.random() < 0.08 and m1 - m0 > 20:
        _bus_stop(mb, f, (m0 + m1) / 2, side * (hw + 1.8), side)
    front = side * (hw + SIDEWALK_M)
    b0, b1 = (
        (24.0 if net.node_kind[a] == "roundabout" else hw),
        length - (24.0 if net.node_kind[b] == "roundabout" else hw),
    )
    if cell_kind == "open":
        return
    if urban:
        _urban_facades(mb, world, f, b0, b1, front, side, rng)
    else:
        _suburban_lots(mb, world, f, b0, b1, front, side, rng)
    world.walkways.append((f.xy(m0, side * (hw + 1.8)), f.xy(m1, side * (hw + 1.8))))
    world.crossings.append((f.xy(m0 - 3.0, side * (hw + 1.8)), f.xy(m0 - 3.0, -side * (hw + 1.8))))


def _open_land(mb, f: _Frame2D, length, hw, side, rng) -> None:
    """The link road: grass verges, a fence on one side, sparse lamps and trees."""
    c = f.xy(length / 2, side * (hw + 20.0))
    mb.add_box((c[0], c[1], 0.025), (length + 2 * hw, 40.0, 0.05), f.yaw, "grass")
    if side > 0:
        _box_along(mb, None, f, 0.0, length, side * (hw + 9.0), side * (hw + 9.05), 0.0, 1.3, "metal")
    for s in np.arange(10.0, length - 10.0, 40.0):
        _lamp(mb, f, s, side * (hw + 0.6), side, rng)
    for _ in range(int(length / 60)):
        _tree(mb, f.xy(rng.uniform(0, length), side * rng.uniform(hw + 12, hw + 35)), rng)


def _inset_polygon(pts: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Move each side of a CCW convex polygon inwards by its offset; new corner points."""
    n = len(pts)
    lines = []
    for i in range(n):
        p, q = pts[i], pts[(i + 1) % n]
        u = (q - p) / np.linalg.norm(q - p)
        lines.append((p + np.array([-u[1], u[0]]) * offsets[i], u))
    out = []
    for i in range(n):
        (p, u), (q, w) = lines[i - 1], lines[i]
        den = u[0] * w[1] - u[1] * w[0]
        t = ((q[0] - p[0]) * w[1] - (q[1] - p[1]) * w[0]) / den
        out.append(p + t * u)
    return np.array(out)


def _cell_slab(mb, net: StreetNetwork, corners: list[int], kind: str, area: str) -> None:
    """Raised kerb/sidewalk slab over a block, with corners cut back at roundabouts."""
    pts = net.xy[corners]
    hw = np.array([net.edge_half_width[net.edge_between_any(corners[i], corners[(i + 1) % 4])] for i in range(4)])
    poly = _inset_polygon(pts, hw)
    out = []
    for i, node in enumerate(corners):
        if net.node_kind[node] == "roundabout":
            prev, nxt = poly[i - 1], poly[(i + 1) % 4]
            for other in (prev, nxt):
                d = other - poly[i]
                out.append(poly[i] + d / np.linalg.norm(d) * 11.0)
        else:
            out.append(poly[i])
    top = "sidewalk" if kind == "block" else ("concrete" if area == "A" else "asphalt")
    mb.add(prism_mesh(np.array(out), 0.0, KERB_HEIGHT_M), top)


def _roundabout_island(mb, xy, rng) -> None:
    mb.add(cylinder_mesh(xy, 6.0, 0.0, 0.25, sides=16), "grass")
    mb.add(cylinder_mesh(xy, 0.8, 0.0, rng.uniform(1.5, 4.0), sides=8), "concrete")
    for a in rng.uniform(0, 2 * np.pi, 2):
        _tree(mb, xy + 3.5 * np.array([np.cos(a), np.sin(a)]), rng)


def _open_cell_furniture(mb, net, corners, area, rng) -> None:
    """A square (A: benches, trees, a fountain) or a parking lot (B: a few cars, lamps)."""
    c = net.xy[corners].mean(axis=0)
    if area == "A":
        mb.add(cylinder_mesh(c, 3.0, 0.0, 0.7, sides=12), "concrete")
        f = _Frame2D(c, np.array([1.0, 0.0]))
        for _k in range(4):
            _bench(mb, f, rng.uniform(-20, 20), rng.uniform(-20, 20))
            _tree(mb, c + rng.uniform(-25, 25, 2), rng)
    else:
        for _ in range(4):
            p = c + rng.uniform(-30, 30, 2)
            add_car(mb, p, float(rng.choice([0.0, np.pi / 2])), rng)
        for dx in (-20.0, 20.0):
            mb.add(cylinder_mesh(c + np.array([dx, 0.0]), 0.1, 0.0, 9.0, sides=6), "metal")


def build_world(cfg: TownConfig, seed: int) -> World:
    """Build the network and the whole static mesh for ``seed``."""
    rng = np.random.default_rng(seed)
    net = build_network(cfg, rng)
    mb = MeshBuilder()
    lo, hi = net.xy.min(axis=0) - 300.0, net.xy.max(axis=0) + 300.0
    mb.add(prism_mesh(np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]]), -0.1, 0.0), "asphalt")
    world = World(net, np.zeros((0, 3)), np.zeros((0, 3), np.int32), np.zeros(0, np.int16))
    side_kind: dict[tuple[int, int], str] = {}
    for corners, area, kind in net.cells:
        _cell_slab(mb, net, corners, kind, area)
        if kind == "open":
            _open_cell_furniture(mb, net, corners, area, rng)
        for i in range(4):
            a, b = corners[i], corners[(i + 1) % 4]
            e = net.edge_between_any(a, b)
            side_kind[(e, 1 if net.edges[e] == (a, b) else -1)] = kind
    edge_rng = np.random.default_rng([seed, 1])  # its own stream for the choice (the sides drawn after differ)
    open_share = {"A": cfg.area_a.open_outer_share, "B": cfg.area_b.open_outer_share, "L": 0.0}
    for e in range(len(net.edges)):
        for side in (1, -1):
            kind = side_kind.get((e, side), "outer")
            if kind == "outer" and edge_rng.random() < open_share[net.edge_area[e]]:
                kind = "edge"  # the town ends here: open land beyond this street
            if kind == "outer" and net.edge_area[e] != "L":
                _outer_slab(mb, net, e, side)
            _street_side(mb, world, net, e, side, kind, rng)
    for n, kind in enumerate(net.node_kind):
        if kind == "roundabout":
            _roundabout_island(mb, net.xy[n], rng)
    world.vertices, world.faces, world.materials = mb.build()
    return world


def _outer_slab(mb, net: StreetNetwork, e: int, side: int) -> None:
    """Sidewalk beyond the town's outermost streets (the town goes on beyond the map)."""
    a, b = net.edges[e]
    f = _Frame2D(net.xy[a], (net.xy[b] - net.xy[a]) / np.linalg.norm(net.xy[b] - net.xy[a]))
    length = float(np.linalg.norm(net.xy[b] - net.xy[a]))
    hw = net.edge_half_width[e]
    _box_along(mb, None, f, -hw, length + hw, side * hw, side * (hw + 40.0), 0.0, KERB_HEIGHT_M, "sidewalk")

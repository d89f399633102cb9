"""The static town: ground, kerbs, buildings, parked cars and street furniture, as triangles.

Geometry follows the street network (:mod:`lidarodom.sim.streets`): every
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

from lidarodom.sim.buildings import (
    KERB_HEIGHT_M,
    SIDEWALK_M,
    Block,
    Clearance,
    StreetFrame,
    box_along,
    suburban_lots,
    urban_facades,
)
from lidarodom.sim.meshes import CAR_LENGTH_M, MeshBuilder, add_car, add_tree, cylinder_mesh, draw_car, prism_mesh
from lidarodom.sim.streets import StreetNetwork, TownConfig, build_network

__all__ = ["CAR_SIZE", "World", "build_world"]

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
    clearance: Clearance | None = field(default=None, repr=False)  # where buildings may stand (of the network)

    @property
    def n_triangles(self) -> int:
        return len(self.faces)


def _lamp(mb: MeshBuilder, f: StreetFrame, s, off, side, rng) -> None:
    xy = f.xy(s, off)
    h = rng.uniform(6.5, 9.0)
    mb.add(cylinder_mesh(xy, 0.09, 0.0, h, sides=6), "metal")
    arm = f.xy(s, off - side * 0.9)
    mb.add_box((arm[0], arm[1], h - 0.1), (0.3, 1.8, 0.15), f.yaw, "metal")


def _sign(mb: MeshBuilder, f: StreetFrame, s, off) -> None:
    xy = f.xy(s, off)
    mb.add(cylinder_mesh(xy, 0.04, 0.0, 2.6, sides=4), "metal")
    mb.add_box((xy[0], xy[1], 2.6), (0.05, 0.65, 0.65), f.yaw, "sign")


def _bench(mb: MeshBuilder, f: StreetFrame, s, off) -> None:
    xy = f.xy(s, off)
    mb.add_box((xy[0], xy[1], 0.42), (1.8, 0.5, 0.08), f.yaw, "wood")
    mb.add_box((xy[0], xy[1], 0.2), (1.6, 0.1, 0.4), f.yaw, "metal")


def _bus_stop(mb: MeshBuilder, f: StreetFrame, s, off, side) -> None:
    back = f.xy(s, off + side * 0.7)
    mb.add_box((back[0], back[1], 1.3), (4.0, 0.05, 2.2), f.yaw, "glass")
    roof = f.xy(s, off)
    mb.add_box((roof[0], roof[1], 2.5), (4.2, 1.6, 0.1), f.yaw, "metal")
    for ds in (-2.0, 2.0):
        p = f.xy(s + ds, off)
        mb.add_box((p[0], p[1], 1.3), (0.05, 1.4, 2.2), f.yaw, "glass")


def _parked_cars(
    mb: MeshBuilder,
    f: StreetFrame,
    rng: np.random.Generator,
    *,
    along: tuple[float, float],
    off: float,
    occupancy: float,
    leaving: tuple[World, int, float] | None = None,
) -> None:
    """A row of parked cars over ``along`` = (s0, s1) at offset ``off``; with ``leaving`` = (world,
    travel sign, lane offset), a few spaces are handed to the traffic as cars that will pull out."""
    s0, s1 = along
    s = s0
    while s < s1 - 5.0:
        length = rng.uniform(*CAR_LENGTH_M)
        if leaving is not None and rng.random() < 0.04:
            world, sign, lane = leaving
            xy = f.xy(s + length / 2, off)
            heading = f.yaw + (0.0 if sign > 0 else np.pi)
            # Offsets as seen in the direction of travel (left positive).
            world.leaving_spots.append((float(xy[0]), float(xy[1]), float(heading), float(sign * (lane - off))))
        elif rng.random() < occupancy:
            yaw = f.yaw + rng.normal(0, 0.03) + (np.pi if rng.random() < 0.1 else 0.0)
            xy = f.xy(s + length / 2, off + rng.normal(0, 0.12))
            length, width, paint = draw_car(rng, length=length)
            add_car(mb, xy, yaw, length=length, width=width, paint=paint)
        s += length + rng.uniform(0.6, 1.6)
        if rng.random() < 0.08:
            s += rng.uniform(4.0, 10.0)  # a driveway or loading zone


def _street_side(mb, world, net, e, side, cell_kind, rng) -> None:
    """Everything on one side (side = +1 left, -1 right of a -> b) of street e."""
    a, b = net.edges[e]
    f = StreetFrame(net.xy[a], (net.xy[b] - net.xy[a]) / np.linalg.norm(net.xy[b] - net.xy[a]))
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
        occupancy = 0.8 if urban else 0.45
        _parked_cars(
            mb, f, rng, along=(m0, m1), off=side * (hw - 1.1), occupancy=occupancy, leaving=(world, sign, lane)
        )
    kerb = side * (hw + 0.5)
    for s in np.arange(m0, m1, rng.uniform(8.0, 14.0) if urban else 17.0):
        if rng.random() < (0.75 if urban else 0.3):
            add_tree(mb, f.xy(s + rng.uniform(-1, 1), side * (hw + 0.9)), rng)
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
    if world.clearance is None:  # computed once per town, on first use
        world.clearance = Clearance.of(net)
    block = Block(clearance=world.clearance, footprints=world.footprints, f=f, s0=b0, s1=b1, front=front, side=side)
    (urban_facades if urban else suburban_lots)(mb, block, rng)
    world.walkways.append((f.xy(m0, side * (hw + 1.8)), f.xy(m1, side * (hw + 1.8))))
    world.crossings.append((f.xy(m0 - 3.0, side * (hw + 1.8)), f.xy(m0 - 3.0, -side * (hw + 1.8))))


def _open_land(mb, f: StreetFrame, length, hw, side, rng) -> None:
    """The link road: grass verges, a fence on one side, sparse lamps and trees."""
    c = f.xy(length / 2, side * (hw + 20.0))
    mb.add_box((c[0], c[1], 0.025), (length + 2 * hw, 40.0, 0.05), f.yaw, "grass")
    if side > 0:
        box_along(
            mb, f, along=(0.0, length), across=(side * (hw + 9.0), side * (hw + 9.05)), z=(0.0, 1.3), material="metal"
        )
    for s in np.arange(10.0, length - 10.0, 40.0):
        _lamp(mb, f, s, side * (hw + 0.6), side, rng)
    for _ in range(int(length / 60)):
        add_tree(mb, f.xy(rng.uniform(0, length), side * rng.uniform(hw + 12, hw + 35)), rng)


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
        add_tree(mb, xy + 3.5 * np.array([np.cos(a), np.sin(a)]), rng)


def _open_cell_furniture(mb, net, corners, area, rng) -> None:
    """A square (A: benches, trees, a fountain) or a parking lot (B: a few cars, lamps)."""
    c = net.xy[corners].mean(axis=0)
    if area == "A":
        mb.add(cylinder_mesh(c, 3.0, 0.0, 0.7, sides=12), "concrete")
        f = StreetFrame(c, np.array([1.0, 0.0]))
        for _k in range(4):
            _bench(mb, f, rng.uniform(-20, 20), rng.uniform(-20, 20))
            add_tree(mb, c + rng.uniform(-25, 25, 2), rng)
    else:
        for _ in range(4):
            p = c + rng.uniform(-30, 30, 2)
            yaw = float(rng.choice([0.0, np.pi / 2]))
            length, width, paint = draw_car(rng)
            add_car(mb, p, yaw, length=length, width=width, paint=paint)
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
    f = StreetFrame(net.xy[a], (net.xy[b] - net.xy[a]) / np.linalg.norm(net.xy[b] - net.xy[a]))
    length = float(np.linalg.norm(net.xy[b] - net.xy[a]))
    hw = net.edge_half_width[e]
    box_along(
        mb,
        f,
        along=(-hw, length + hw),
        across=(side * hw, side * (hw + 40.0)),
        z=(0.0, KERB_HEIGHT_M),
        material="sidewalk",
    )

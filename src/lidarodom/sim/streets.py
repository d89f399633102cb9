"""The street network of the procedural town: two grid areas joined by a link road.

Area A (training) is a dense old-town grid of one-way two-lane streets with a
two-way ring; area B (never seen in training) is a coarser suburban grid of
two-way streets.  Node positions are jittered so that streets meet at
70-110 degrees rather than exactly square, a few nodes are roundabouts and a
few grid cells are open squares or parking lots.  The link road between the
areas has two bends and runs through open land.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

__all__ = ["AreaConfig", "StreetNetwork", "TownConfig", "build_network"]


class AreaConfig(BaseModel):
    """One grid area of the town."""

    model_config = ConfigDict(extra="forbid")

    n_x: int = Field(6, ge=2, description="grid nodes along x")
    n_y: int = Field(5, ge=2, description="grid nodes along y")
    spacing_m: tuple[float, float] = (70.0, 110.0)
    jitter_m: float = Field(5.0, ge=0)
    one_way: bool = True
    half_width_m: float = Field(5.5, gt=3, description="street centreline to kerb")
    n_roundabouts: int = Field(2, ge=0)
    n_open_cells: int = Field(2, ge=0, description="squares (A) or parking lots (B)")
    style: str = Field("urban", pattern="^(urban|suburban)$")
    open_outer_share: float = Field(
        0.0,
        ge=0,
        le=1,
        description="share of the outer street sides that face open land (the town's edge) instead of more town",
    )


def _default_area_b() -> AreaConfig:
    return AreaConfig(
        n_x=5,
        n_y=4,
        spacing_m=(100.0, 150.0),
        jitter_m=8.0,
        one_way=False,
        half_width_m=6.5,
        n_roundabouts=3,
        n_open_cells=2,
        style="suburban",
    )


class TownConfig(BaseModel):
    """The whole town: area A, area B and the link road between them."""

    model_config = ConfigDict(extra="forbid")

    # Area A ends in open land on some of its outer streets, so that a training drive
    # there sees scenes with structure on one side only, as on the link road or in B's lots.
    area_a: AreaConfig = Field(default_factory=lambda: AreaConfig(open_outer_share=0.4))
    area_b: AreaConfig = Field(default_factory=_default_area_b)
    link_length_m: float = Field(90.0, ge=40.0, description="open land between A and B")


@dataclass
class StreetNetwork:
    """Nodes (intersections), undirected edges (streets) and the grid cells between them."""

    xy: np.ndarray  # (N, 2) node positions
    node_area: list[str]  # "A" | "B" | "L" (link bend)
    node_kind: list[str]  # "plain" | "roundabout" | "bend"
    edges: list[tuple[int, int]]  # undirected, a < b not required
    edge_two_way: list[bool]
    edge_forward: list[bool]  # for one-way edges: True when the allowed direction is a -> b
    edge_half_width: list[float]
    edge_area: list[str]
    cells: list[tuple[list[int], str, str]]  # (node ids CCW, area, "block"|"open")
    x_split: float  # frames with x < x_split are in area A
    link_nodes: list[int] = field(default_factory=list)  # A-side node, bends, B-side node
    out: dict[int, list[tuple[int, int]]] = field(default_factory=dict)  # node -> [(next, edge)]

    def __post_init__(self) -> None:
        self.out = {n: [] for n in range(len(self.xy))}
        for e, (a, b) in enumerate(self.edges):
            if self.edge_two_way[e] or self.edge_forward[e]:
                self.out[a].append((b, e))
            if self.edge_two_way[e] or not self.edge_forward[e]:
                self.out[b].append((a, e))

    def area_of_xy(self, x: np.ndarray) -> np.ndarray:
        return np.where(np.asarray(x) < self.x_split, "A", "B")

    def edge_between(self, a: int, b: int) -> int:
        for m, e in self.out[a]:
            if m == b:
                return e
        raise KeyError(f"no street from node {a} to node {b}")

    def edge_between_any(self, a: int, b: int) -> int:
        """The street joining a and b, whatever its direction of travel."""
        for e, (p, q) in enumerate(self.edges):
            if (p, q) in ((a, b), (b, a)):
                return e
        raise KeyError(f"no street joins nodes {a} and {b}")

    def lane_offsets(self, e: int) -> tuple[float, ...]:
        """Left offsets (m) of the lanes in the direction of travel."""
        if self.edge_two_way[e]:
            return (-0.32 * self.edge_half_width[e],)
        return (-1.6, 1.6)

    def shortest_path(self, start: int, goal: int, *, previous: int = -1) -> list[int]:
        """Fewest-edges directed path (breadth-first), start and goal included.

        With ``previous`` (the node the car arrives from) the path never turns
        back along the street it came in on, neither at ``start`` nor later:
        the search runs over (node, came-from) states, as a car drives.  A dead
        end is the one place where turning back is allowed.
        """
        prev: dict[tuple[int, int], tuple[int, int] | None] = {(start, previous): None}
        queue = deque([(start, previous)])
        end = None
        while queue:
            state = queue.popleft()
            here, came_from = state
            if here == goal:
                end = state
                break
            exits = [m for m, _ in self.out[here] if m != came_from] or [m for m, _ in self.out[here]]
            for m in exits:
                if (m, here) not in prev:
                    prev[(m, here)] = state
                    queue.append((m, here))
        if end is None:
            raise ValueError(f"node {goal} cannot be reached from node {start}")
        path = []
        while end is not None:
            path.append(end[0])
            end = prev[end]
        return path[::-1]

    def nodes_in(self, area: str) -> list[int]:
        return [n for n, a in enumerate(self.node_area) if a == area]


def _grid_lines(n: int, spacing: tuple[float, float], rng: np.random.Generator) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(rng.uniform(*spacing, size=n - 1))])


def _add_grid(cfg: AreaConfig, area: str, x0: float, rng, parts: dict) -> np.ndarray:
    """Append one grid area's nodes, edges and cells to ``parts``; returns its node ids (n_x, n_y)."""
    gx = x0 + _grid_lines(cfg.n_x, cfg.spacing_m, rng)
    gy = _grid_lines(cfg.n_y, cfg.spacing_m, rng)
    gy -= gy.mean()
    base = len(parts["xy"])
    ids = base + np.arange(cfg.n_x * cfg.n_y).reshape(cfg.n_x, cfg.n_y)
    for i in range(cfg.n_x):
        for j in range(cfg.n_y):
            jit = rng.uniform(-cfg.jitter_m, cfg.jitter_m, 2)
            parts["xy"].append((gx[i] + jit[0], gy[j] + jit[1]))
            parts["area"].append(area)
            parts["kind"].append("plain")
    interior = [ids[i, j] for i in range(1, cfg.n_x - 1) for j in range(1, cfg.n_y - 1)]
    for n in rng.permutation(interior)[: cfg.n_roundabouts]:
        parts["kind"][int(n)] = "roundabout"

    def add_edge(a, b, line_index, n_lines, positive):
        boundary = line_index in (0, n_lines - 1)
        two_way = (not cfg.one_way) or boundary
        parts["edges"].append((int(a), int(b)))
        parts["two_way"].append(two_way)
        # Alternate the direction of one-way streets line by line (Manhattan style).
        parts["forward"].append(bool((line_index % 2 == 0) == positive))
        parts["half_width"].append(cfg.half_width_m)
        parts["edge_area"].append(area)

    for i in range(cfg.n_x):
        for j in range(cfg.n_y - 1):
            add_edge(ids[i, j], ids[i, j + 1], i, cfg.n_x, True)
    for j in range(cfg.n_y):
        for i in range(cfg.n_x - 1):
            add_edge(ids[i, j], ids[i + 1, j], j, cfg.n_y, True)
    cells = [(i, j) for i in range(cfg.n_x - 1) for j in range(cfg.n_y - 1)]
    open_cells = {cells[k] for k in rng.permutation(len(cells))[: cfg.n_open_cells]}
    for i, j in cells:
        corners = [int(ids[i, j]), int(ids[i + 1, j]), int(ids[i + 1, j + 1]), int(ids[i, j + 1])]
        parts["cells"].append((corners, area, "open" if (i, j) in open_cells else "block"))
    return ids


def build_network(cfg: TownConfig, rng: np.random.Generator) -> StreetNetwork:
    """Lay out areas A and B side by side (A west, B east) and join them by a link road."""
    parts: dict = {
        k: [] for k in ("xy", "area", "kind", "edges", "two_way", "forward", "half_width", "edge_area", "cells")
    }
    ids_a = _add_grid(cfg.area_a, "A", 0.0, rng, parts)
    x_east_a = max(parts["xy"][int(n)][0] for n in ids_a[-1])
    ids_b = _add_grid(cfg.area_b, "B", x_east_a + cfg.link_length_m, rng, parts)
    start = int(ids_a[-1, len(ids_a[-1]) // 2])
    end = int(ids_b[0, len(ids_b[0]) // 2])
    p0, p1 = np.array(parts["xy"][start]), np.array(parts["xy"][end])
    # Two bends (an S-curve) through open land between the areas.
    bend1 = p0 + (p1 - p0) * 0.3 + np.array([0.0, 20.0])
    bend2 = p0 + (p1 - p0) * 0.7 + np.array([0.0, 20.0])
    chain = [start]
    for p in (bend1, bend2):
        parts["xy"].append(tuple(p))
        parts["area"].append("L")
        parts["kind"].append("bend")
        chain.append(len(parts["xy"]) - 1)
    chain.append(end)
    for a, b in zip(chain[:-1], chain[1:]):
        parts["edges"].append((a, b))
        parts["two_way"].append(True)
        parts["forward"].append(True)
        parts["half_width"].append(cfg.area_b.half_width_m)
        parts["edge_area"].append("L")
    net = StreetNetwork(
        xy=np.array(parts["xy"], float),
        node_area=parts["area"],
        node_kind=parts["kind"],
        edges=parts["edges"],
        edge_two_way=parts["two_way"],
        edge_forward=parts["forward"],
        edge_half_width=parts["half_width"],
        edge_area=parts["edge_area"],
        cells=parts["cells"],
        # The link road is never driven in training, so it counts as unseen (B).
        x_split=float(p0[0] + cfg.area_a.half_width_m + 10.0),
        link_nodes=chain,
    )
    _check_strongly_connected(net)
    return net


def _check_strongly_connected(net: StreetNetwork) -> None:
    """Every node must reach every other one, or a random walk could get stuck."""
    for target in (0, len(net.xy) - 1):
        for n in range(len(net.xy)):
            net.shortest_path(n, target)
            net.shortest_path(target, n)

"""The buildings of the town's street sides, and the street-local frame they are laid out in.

In area A continuous facades with small setbacks, doors, recesses and shop fronts; in area B
detached houses behind fences and hedges, now and then an industrial hall far back.  Each is
kept clear of every street, its sidewalks and the roundabouts (:class:`Clearance`), and its
outline goes to the town's footprints.  :mod:`lidarodom.sim.world` lays out the rest of the
town and calls :func:`urban_facades` or :func:`suburban_lots` per street side.  Every random
draw comes from the caller's generator, in a fixed order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lidarodom.sim.meshes import MeshBuilder, add_tree
from lidarodom.sim.streets import StreetNetwork

__all__ = [
    "KERB_HEIGHT_M",
    "SIDEWALK_M",
    "Block",
    "Clearance",
    "StreetFrame",
    "box_along",
    "suburban_lots",
    "urban_facades",
]

KERB_HEIGHT_M = 0.15
SIDEWALK_M = 3.0


@dataclass
class StreetFrame:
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


@dataclass(frozen=True)
class Clearance:
    """Where a building may stand: clear of every street and its sidewalks, and of the roundabouts."""

    a: np.ndarray  # (E, 2) street start points
    ab: np.ndarray  # (E, 2) street vectors
    clearance: np.ndarray  # (E,) half width + sidewalk, less a little
    roundabouts: np.ndarray  # (R, 2) roundabout centres

    @classmethod
    def of(cls, net: StreetNetwork) -> Clearance:
        """The clearances of the streets of ``net``."""
        a = net.xy[[e[0] for e in net.edges]]
        b = net.xy[[e[1] for e in net.edges]]
        rb = net.xy[[n for n, k in enumerate(net.node_kind) if k == "roundabout"]]
        return cls(a, b - a, np.array(net.edge_half_width) + SIDEWALK_M - 0.05, rb)

    def fits(self, f: StreetFrame, s0, s1, off0, off1) -> bool:
        """True when the footprint [s0, s1] x [off0, off1] of street frame ``f`` keeps clear.

        Corner buildings of one street would otherwise poke into the cross street,
        which meets at 70-110 degrees rather than square.
        """
        a, ab, clearance, rb = self.a, self.ab, self.clearance, self.roundabouts
        ss = np.array([s0, (s0 + s1) / 2, s1])
        oo = np.array([off0, (off0 + off1) / 2, off1])
        pts = np.array([f.xy(si, oi) for si in ss for oi in oo])  # corners, side midpoints, centre
        t = np.clip(np.einsum("kej,ej->ke", pts[:, None, :] - a[None], ab) / np.einsum("ej,ej->e", ab, ab), 0, 1)
        d = np.linalg.norm(pts[:, None, :] - (a[None] + t[..., None] * ab[None]), axis=2)
        if np.any(d < clearance[None, :]):
            return False
        return not (len(rb) and np.any(np.linalg.norm(pts[:, None, :] - rb[None], axis=2) < 24.0))


@dataclass(frozen=True, kw_only=True)
class Block:
    """The built side of a street between two corners: what its facades or lots are laid out in."""

    clearance: Clearance  # of the town's streets
    footprints: list[np.ndarray]  # the town's building outlines: each building adds its own
    f: StreetFrame  # the street's frame
    s0: float  # start and end along the street [m]
    s1: float
    front: float  # the offset of the block's street front (the sidewalk's far edge) [m]
    side: int  # +1 left, -1 right of the street's direction


def urban_facades(mb: MeshBuilder, block: Block, rng: np.random.Generator) -> None:
    """Continuous facades: buildings of varied width/height, recessed doors and shop fronts."""
    fits, footprints = block.clearance.fits, block.footprints
    f, s0, s1, front, side = block.f, block.s0, block.s1, block.front, block.side
    s = s0
    while s < s1 - 6.0:
        width = min(rng.uniform(8.0, 24.0), s1 - s)
        setback = rng.uniform(0.0, 1.5) if rng.random() > 0.1 else rng.uniform(3.0, 6.0)
        height, depth = rng.uniform(9.0, 21.0), rng.uniform(10.0, 16.0)
        base = front + side * setback
        while width >= 6.0 and not fits(f, s, s + width, base, base + side * depth):
            width *= 0.75  # a narrower building may still fit beside the cross street
        if width < 6.0:
            s += 2.0  # not here: try a little further along
            continue
        box_along(
            mb,
            f,
            along=(s, s + width),
            across=(base + side * 1.0, base + side * depth),
            z=(0.0, height),
            material="facade",
            footprints=footprints,
        )
        x = s
        while x < s + width - 0.5:  # ground-floor front: piers, shop windows, door recesses
            w = min(rng.uniform(1.5, 5.0), s + width - x)
            recess = rng.choice([0.0, 0.4, 1.0], p=[0.55, 0.25, 0.2])
            if recess < 1.0:
                mat = "facade" if recess == 0.0 else "glass"
                box_along(
                    mb,
                    f,
                    along=(x, x + w),
                    across=(base + side * recess, base + side * 1.0),
                    z=(0.0, 3.2),
                    material=mat,
                )
            else:
                box_along(
                    mb,
                    f,
                    along=(x + w / 2 - 0.8, x + w / 2 + 0.8),
                    across=(base + side * 0.95, base + side * 1.0),
                    z=(0.0, 2.2),
                    material="door",
                )
            box_along(mb, f, along=(x, x + w), across=(base, base + side * 1.0), z=(3.2, height), material="facade")
            x += w
        s += width
        if rng.random() < 0.15:
            s += rng.uniform(2.0, 8.0)  # a gap between buildings (an alley, a gate)


def suburban_lots(mb: MeshBuilder, block: Block, rng: np.random.Generator) -> None:
    """Detached houses behind fences or hedges; now and then an industrial hall far back."""
    fits, footprints = block.clearance.fits, block.footprints
    f, s0, s1, front, side = block.f, block.s0, block.s1, block.front, block.side
    if rng.random() < 0.25:
        setback = rng.uniform(10.0, 20.0)
        near, far = front + side * setback, front + side * (setback + 25)
        for margin in (10.0, 18.0, 28.0):  # as long as it stays clear of the cross streets
            if s1 - s0 - 2 * margin > 20.0 and fits(f, s0 + margin, s1 - margin, near, far):
                box_along(
                    mb,
                    f,
                    along=(s0 + margin, s1 - margin),
                    across=(near, far),
                    z=(0.0, rng.uniform(7.0, 10.0)),
                    material="concrete",
                    footprints=footprints,
                )
                break
        return
    s = s0
    while s < s1 - 8.0:
        width = min(rng.uniform(9.0, 15.0), s1 - s)
        setback, depth = rng.uniform(4.0, 9.0), rng.uniform(8.0, 12.0)
        if not fits(f, s + 1.5, s + width - 1.5, front + side * setback, front + side * (setback + depth)):
            s += 3.0
            continue
        box_along(
            mb,
            f,
            along=(s + 1.5, s + width - 1.5),
            across=(front + side * setback, front + side * (setback + depth)),
            z=(0.0, rng.uniform(5.0, 8.0)),
            material="facade",
            footprints=footprints,
        )
        if rng.random() < 0.6:  # fence with a gate gap
            gate = rng.uniform(s + 1.0, s + width - 3.0)
            for a, b in ((s, gate), (gate + 2.5, s + width)):
                if b - a > 0.3:
                    box_along(
                        mb,
                        f,
                        along=(a, b),
                        across=(front + side * 0.1, front + side * 0.15),
                        z=(KERB_HEIGHT_M, rng.uniform(0.9, 1.6)),
                        material="metal",
                    )
        elif rng.random() < 0.5:
            box_along(
                mb,
                f,
                along=(s, s + width),
                across=(front + side * 0.2, front + side * 1.0),
                z=(KERB_HEIGHT_M, rng.uniform(1.2, 1.9)),
                material="foliage",
            )
        if rng.random() < 0.4:
            add_tree(mb, f.xy(s + width / 2, front + side * rng.uniform(2.0, 3.5)), rng)
        s += width + rng.uniform(0.0, 3.0)


def box_along(
    mb: MeshBuilder,
    f: StreetFrame,
    *,
    along: tuple[float, float],
    across: tuple[float, float],
    z: tuple[float, float],
    material: str,
    footprints: list[np.ndarray] | None = None,
) -> None:
    """A box spanning ``along`` = (s0, s1) the street, ``across`` = (off0, off1) it and ``z`` = (z0, z1) up.

    With ``footprints``, its outline is added to them (the town's building outlines).
    """
    (s0, s1), (off0, off1), (z0, z1) = along, across, z
    c = f.xy((s0 + s1) / 2, (off0 + off1) / 2)
    mb.add_box((c[0], c[1], (z0 + z1) / 2), (abs(s1 - s0), abs(off1 - off0), z1 - z0), f.yaw, material)
    if footprints is not None:
        footprints.append(np.array([f.xy(s0, off0), f.xy(s1, off0), f.xy(s1, off1), f.xy(s0, off1)]))

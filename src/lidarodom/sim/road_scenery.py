"""The scenery beside a road of :mod:`lidarodom.sim.roads`: terrain, surface and what stands by it.

A :class:`_Scene` places things in road coordinates (arc length along the centreline,
offset to its left) and keeps them off the paved surface, even on the inside of a bend
where the road comes back.  One function per kind of road lays out its scenery: the
median barrier, guard rails or noise walls, signs and gantries of the highway; the
posts, trees, crops, poles, fences and houses of the rural roads, the avenue and
the fields; the parked cars, street lights, trees, houses and gates of the suburb; the
rows of cars, the supermarket and the hedges of the car park.  :func:`dress_road`
builds it all and returns the triangles.  Every random choice comes from the caller's
generator, in a fixed order, so a seed gives the same scenery.
"""

from __future__ import annotations

import numpy as np

from lidarodom.sim.meshes import MeshBuilder, TreeShape, add_tree, boxes_mesh, car_parts, cylinder_mesh, draw_car
from lidarodom.sim.road_like import Road

__all__ = ["dress_road"]


_ROADSIDE_TREE = TreeShape(trunk_m=(2.2, 4.0), trunk_radius_m=(0.12, 0.3), crown_m=(1.5, 3.2))
_HEDGE_TREE = TreeShape(trunk_m=(2.2, 3.5), trunk_radius_m=0.2, crown_m=(1.5, 2.8))  # the car park's
_BIN = 135.0  # metres: the terrain reaches 130 m beside the road


class _Scene:
    """Accumulates the road's scenery, placed in road coordinates (s, lateral offset)."""

    def __init__(self, world: Road, rng: np.random.Generator) -> None:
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
            near = (self._bins.get((i + di, j + dj)) for di in (-1, 0, 1) for dj in (-1, 0, 1))
            cand: list[np.ndarray] = [c for c in near if c is not None]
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

    def rail(
        self,
        *,
        along: tuple[float, float],
        off: float,
        z: tuple[float, float],
        material: str,
        step: float = 4.0,
        thick: float = 0.1,
    ) -> None:
        """A band (guard rail, wall, hedge) over ``along`` = (s0, s1) at ``off``, ``z`` = (z0, z1), in ``step``s."""
        (s0, s1), (z0, z1) = along, z
        for s in np.arange(s0, s1, step):
            seg = min(step, s1 - s)
            self.box(s + seg / 2, off, (z0 + z1) / 2, (seg + 0.05, thick, z1 - z0), material)

    def tree(self, s, off) -> None:
        if abs(off) > self.w.kind.paved + 8.0 and not self.clear(s, off, 2.5):
            return  # on the inside of a bend it would stand on the road further along
        x, y, z, _ = self.w.at(s, off)
        add_tree(self.mb, (float(x), float(y)), self.rng, shape=_ROADSIDE_TREE, z=float(z))

    def pole(self, s, off, height, radius, material) -> None:
        x, y, z, _ = self.w.at(s, off)
        self.mb.add(cylinder_mesh((float(x), float(y)), radius, float(z), float(z) + height, 6), material)

    def car(self, s, off, yaw_extra=0.0) -> None:
        """A parked car at (s, off), turned ``yaw_extra`` from the road's heading."""
        length, width, paint = draw_car(self.rng)
        along, across = np.cos(yaw_extra), np.sin(yaw_extra)  # the car's axis in road coordinates
        for part in car_parts(length, width):
            material = part.material or paint
            self.box(s + along * part.along, off + across * part.along, part.height, part.size, material, yaw_extra)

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
    sc.rail(along=(0.0, L), off=0.0, z=(0.0, 0.8), material="concrete", thick=0.5)  # the median barrier
    pos = 0.0
    while pos < L:
        span = rng.uniform(300.0, 800.0)
        for side in (1, -1):
            if rng.random() < 0.2:  # a noise wall instead of the guard rail
                wall = (0.0, rng.uniform(3.0, 4.5))
                sc.rail(along=(pos, pos + span), off=side * 17.0, z=wall, material="concrete", thick=0.3)
            else:
                sc.rail(along=(pos, pos + span), off=side * 15.8, z=(0.45, 0.75), material="metal")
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
            sc.rail(along=(pos, pos + span), off=side * off, z=(0.85, 0.95), material="wood", step=6.0, thick=0.05)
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
                thick = 0.08 if mat == "metal" else 0.7
                for along in ((s, s + gate), (s + gate + 2.5, s + width)):  # a fence or hedge, a gate between
                    sc.rail(along=along, off=side * (front + 0.1), z=(z0, z1), material=mat, step=3.0, thick=thick)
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
                length, width, paint = draw_car(rng, length_m=(3.8, 4.9))
                yc_j = yc + rng.normal(0, 0.15)
                for part in car_parts(length, width):
                    centre = (xc + np.cos(yaw) * part.along, yc_j + np.sin(yaw) * part.along, part.height)
                    sc.boxes.setdefault(part.material or paint, []).append((*centre, *part.size, yaw))
    for k in range(n_aisles - 1):
        for xc in np.arange(10.0, aisle_m - 6.0, 28.0):
            sc.mb.add(cylinder_mesh((xc, k * spacing + spacing / 2), 0.12, 0.0, 9.0, 6), "metal")
    # A supermarket at one end, hedges and trees along the sides.
    sc.mb.add_box((x1 + 25.0, (y0 + y1) / 2, 4.5), (40.0, (y1 - y0) * 0.9, 9.0), 0.0, "facade")
    for yy in (y0 - 1.0, y1 + 1.0):
        sc.mb.add_box(((x0 + x1) / 2, yy, 0.8), (x1 - x0, 1.0, 1.6), 0.0, "foliage")
        for xc in np.arange(x0, x1, 12.0):
            if rng.random() < 0.6:
                add_tree(sc.mb, (xc, yy + np.sign(yy) * 3.0), rng, shape=_HEDGE_TREE)
    sc.mb.add_box((x0 - 1.0, (y0 + y1) / 2, 1.0), (0.3, y1 - y0, 2.0), 0.0, "concrete")


def dress_road(
    world: Road, rng: np.random.Generator, *, carpark_layout: tuple[int, float, float] | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, faces, materials) of the terrain, the road surface and the scenery of ``world``.

    ``carpark_layout`` is the car park's (aisles, aisle length, aisle spacing), as its
    centreline was laid out; other kinds take None.
    """
    kind_name = world.config.kind
    if (kind_name == "carpark") != (carpark_layout is not None):
        raise ValueError(
            f"carpark_layout is a car park's, and a car park needs one: a {kind_name} road got {carpark_layout!r}"
        )
    sc = _Scene(world, rng)
    _terrain(sc, rng)
    if carpark_layout is not None:  # a car park (checked above)
        _carpark(sc, rng, *carpark_layout)
    else:
        kind = world.kind
        _road_surface(sc, kind.paved if kind_name != "suburb" else kind.paved + 0.01)
        {"highway": lambda: _highway(sc, rng), "suburb": lambda: _suburb(sc, rng)}.get(
            kind_name, lambda: _rural(sc, rng, avenue=kind_name == "avenue", fields=kind_name == "fields")
        )()
    return sc.build()

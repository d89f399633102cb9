"""Triangle-mesh primitives for the procedural town, accumulated into one soup.

Every triangle carries a material id; materials set how much light a surface
returns (albedo) and whether it is retro-reflective.  Shapes are built from a
few primitives (oriented boxes, convex prisms, cylinders, spheres), which is
all a 16-beam LiDAR can tell apart at street scale.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "CAR_LENGTH_M",
    "CAR_WIDTH_M",
    "MATERIALS",
    "MATERIAL_ALBEDO",
    "MATERIAL_RETRO",
    "CarPart",
    "MeshBuilder",
    "TreeShape",
    "add_car",
    "add_tree",
    "box_mesh",
    "car_boxes",
    "car_parts",
    "draw_car",
]

# name -> (albedo in [0, 1], retro-reflective?).  Dark car paint and asphalt
# return little light, which thins the returns on them as on a real sensor.
MATERIALS: dict[str, tuple[float, bool]] = {
    "asphalt": (0.12, False),
    "sidewalk": (0.35, False),
    "grass": (0.25, False),
    "facade": (0.45, False),
    "glass": (0.06, False),
    "door": (0.2, False),
    "car_dark": (0.06, False),
    "car_light": (0.5, False),
    "car_glass": (0.05, False),
    "metal": (0.4, False),
    "wood": (0.3, False),
    "foliage": (0.3, False),
    "bark": (0.2, False),
    "sign": (0.9, True),
    "person": (0.3, False),
    "concrete": (0.4, False),
}
MATERIAL_NAMES = tuple(MATERIALS)
MATERIAL_ID = {name: i for i, name in enumerate(MATERIAL_NAMES)}
MATERIAL_ALBEDO = np.array([MATERIALS[n][0] for n in MATERIAL_NAMES], dtype=np.float32)
MATERIAL_RETRO = np.array([MATERIALS[n][1] for n in MATERIAL_NAMES], dtype=bool)

# Unit cube (centred, side 1) as 8 corners and 12 outward-wound triangles.
_CUBE_V = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)], dtype=np.float64)
_CUBE_F = np.array(
    [
        [0, 1, 3],
        [0, 3, 2],
        [4, 6, 7],
        [4, 7, 5],
        [0, 4, 5],
        [0, 5, 1],
        [2, 3, 7],
        [2, 7, 6],
        [0, 2, 6],
        [0, 6, 4],
        [1, 5, 7],
        [1, 7, 3],
    ],
    dtype=np.int64,
)


def box_mesh(center, size, yaw: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8, 3) and faces (12, 3) of a box rotated by ``yaw`` about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    v = (_CUBE_V * np.asarray(size, float)) @ R.T + np.asarray(center, float)
    return v, _CUBE_F.copy()


def boxes_mesh(centers: np.ndarray, sizes: np.ndarray, yaws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Many boxes at once: (K, 3) centres, (K, 3) sizes, (K,) yaws -> (8K, 3), (12K, 3)."""
    centers = np.asarray(centers, float).reshape(-1, 3)
    sizes = np.asarray(sizes, float).reshape(-1, 3)
    yaws = np.asarray(yaws, float).reshape(-1)
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    local = _CUBE_V[None] * sizes[:, None, :]
    x = local[..., 0] * c - local[..., 1] * s
    y = local[..., 0] * s + local[..., 1] * c
    v = np.stack([x, y, local[..., 2]], axis=-1) + centers[:, None, :]
    f = _CUBE_F[None] + 8 * np.arange(len(centers))[:, None, None]
    return v.reshape(-1, 3), f.reshape(-1, 3)


def prism_mesh(polygon_xy: np.ndarray, z0: float, z1: float) -> tuple[np.ndarray, np.ndarray]:
    """A vertical prism over a convex polygon (M, 2), counter-clockwise, from z0 to z1."""
    p = np.asarray(polygon_xy, float)
    m = len(p)
    v = np.vstack([np.c_[p, np.full(m, z0)], np.c_[p, np.full(m, z1)]])
    faces = []
    for i in range(1, m - 1):  # fan triangulation of the (convex) caps
        faces.append([0, i + 1, i])
        faces.append([m, m + i, m + i + 1])
    for i in range(m):
        j = (i + 1) % m
        faces.append([i, j, m + j])
        faces.append([i, m + j, m + i])
    return v, np.array(faces, dtype=np.int64)


def cylinder_mesh(center_xy, radius: float, z0: float, z1: float, sides: int = 8):
    """A vertical cylinder (as a ``sides``-gon prism)."""
    a = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    poly = np.c_[center_xy[0] + radius * np.cos(a), center_xy[1] + radius * np.sin(a)]
    return prism_mesh(poly, z0, z1)


def _icosahedron() -> tuple[np.ndarray, np.ndarray]:
    g = (1 + 5**0.5) / 2
    v = np.array(
        [
            [-1, g, 0],
            [1, g, 0],
            [-1, -g, 0],
            [1, -g, 0],
            [0, -1, g],
            [0, 1, g],
            [0, -1, -g],
            [0, 1, -g],
            [g, 0, -1],
            [g, 0, 1],
            [-g, 0, -1],
            [-g, 0, 1],
        ],
        float,
    )
    f = np.array(
        [
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ],
        np.int64,
    )
    return v / np.linalg.norm(v, axis=1, keepdims=True), f


_ICO_V, _ICO_F = _icosahedron()


def ellipsoid_mesh(center, radii) -> tuple[np.ndarray, np.ndarray]:
    """A 20-face ellipsoid: enough for a tree crown seen by a 16-beam sensor."""
    return _ICO_V * np.asarray(radii, float) + np.asarray(center, float), _ICO_F.copy()


@dataclass
class MeshBuilder:
    """Accumulates triangles (with a material each) from many primitives."""

    _verts: list[np.ndarray] = field(default_factory=list)
    _faces: list[np.ndarray] = field(default_factory=list)
    _mats: list[np.ndarray] = field(default_factory=list)
    _n_verts: int = 0

    def add(self, mesh: tuple[np.ndarray, np.ndarray], material: str) -> None:
        v, f = mesh
        self._verts.append(np.asarray(v, float))
        self._faces.append(np.asarray(f, np.int64) + self._n_verts)
        self._mats.append(np.full(len(f), MATERIAL_ID[material], np.int16))
        self._n_verts += len(v)

    def add_box(self, center, size, yaw: float, material: str) -> None:
        self.add(box_mesh(center, size, yaw), material)

    @property
    def n_triangles(self) -> int:
        return int(sum(len(f) for f in self._faces))

    def build(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(vertices float64 (V, 3), faces int32 (F, 3), material int16 (F,))."""
        if not self._faces:
            return np.zeros((0, 3)), np.zeros((0, 3), np.int32), np.zeros(0, np.int16)
        return (
            np.vstack(self._verts),
            np.vstack(self._faces).astype(np.int32),
            np.concatenate(self._mats),
        )


# Cars: what 16 beams resolve of one is a body and a cabin.  One shape for the parked cars of the
# town and the roads and for the moving ones; each caller draws its cars' sizes in its own order.
CAR_LENGTH_M = (3.8, 4.8)
CAR_WIDTH_M = (1.7, 1.9)


@dataclass(frozen=True)
class CarPart:
    """One box of a car, in the car's own frame; scalars or arrays (one value per car)."""

    along: Any  # the box centre's offset along the car's axis from the car's centre [m], forward positive
    height: float  # the box centre's height above the car's ground [m]
    size: tuple[Any, Any, Any]  # length, width, height [m]
    material: str | None  # None: the car's paint


def car_parts(length: Any, width: Any) -> tuple[CarPart, CarPart]:
    """The body and the cabin of cars of ``length`` and ``width`` (floats, or arrays of them).

    Example: ``car_parts(4.0, 1.8)[1].along == -0.6`` (the cabin sits towards the rear).
    """
    body = CarPart(0.0, 0.6, (length, width, 0.8), None)
    cabin = CarPart(-0.15 * length, 1.25, (0.55 * length, width - 0.1, 0.5), "car_glass")
    return body, cabin


def draw_car(
    rng: np.random.Generator, *, length_m: tuple[float, float] = CAR_LENGTH_M, length: float | None = None
) -> tuple[float, float, str]:
    """(length, width, paint) of a random car: length (unless given), width, then paint, in that order."""
    length = rng.uniform(*length_m) if length is None else length
    width = rng.uniform(*CAR_WIDTH_M)
    return length, width, "car_dark" if rng.random() < 0.5 else "car_light"


def add_car(mb: MeshBuilder, xy, yaw: float, *, length: float, width: float, paint: str) -> None:
    """A car standing on the ground at ``xy`` heading ``yaw``: its body and cabin boxes."""
    c, s = np.cos(yaw), np.sin(yaw)
    for part in car_parts(length, width):
        centre = (xy[0] + c * part.along, xy[1] + s * part.along, part.height)
        mb.add_box(centre, part.size, yaw, part.material or paint)


def car_boxes(poses: np.ndarray, length: np.ndarray, width: np.ndarray, *, z: Any = 0.0):
    """Box centres (2N, 3), sizes (2N, 3) and yaws (2N,) of N cars (x, y, yaw): body, cabin, car by car."""
    x, y, yaw = poses[:, 0], poses[:, 1], poses[:, 2]
    n = len(x)
    centres, sizes = [], []
    for part in car_parts(length, width):
        centres.append(np.c_[x + np.cos(yaw) * part.along, y + np.sin(yaw) * part.along, z + np.full(n, part.height)])
        sizes.append(np.stack([np.broadcast_to(v, (n,)) for v in part.size], axis=1).astype(float))
    return np.stack(centres, axis=1).reshape(-1, 3), np.stack(sizes, axis=1).reshape(-1, 3), np.repeat(yaw, 2)


@dataclass(frozen=True)
class TreeShape:
    """Ranges a tree is drawn from: trunk height, trunk radius (a number: not drawn) and crown radius [m]."""

    trunk_m: tuple[float, float] = (2.2, 3.5)
    trunk_radius_m: tuple[float, float] | float = (0.12, 0.25)
    crown_m: tuple[float, float] = (1.4, 2.8)


def add_tree(mb: MeshBuilder, xy, rng: np.random.Generator, *, shape: TreeShape = TreeShape(), z: float = 0.0) -> None:
    """A tree on the ground (height ``z``) at ``xy``: a six-sided trunk and an ellipsoid crown.

    Draws the trunk height, its radius (unless fixed), then the crown radius, in that order.
    """
    trunk = rng.uniform(*shape.trunk_m)
    radius = shape.trunk_radius_m if isinstance(shape.trunk_radius_m, float) else rng.uniform(*shape.trunk_radius_m)
    crown = rng.uniform(*shape.crown_m)
    mb.add(cylinder_mesh(xy, radius, z, z + trunk, sides=6), "bark")
    mb.add(ellipsoid_mesh((xy[0], xy[1], z + trunk + 0.7 * crown), (crown, crown, 0.8 * crown)), "foliage")

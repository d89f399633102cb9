"""Ray casting against triangle meshes with Embree (through ``embreex``).

Embree was measured against vectorised analytic casting and a plain trimesh
query (see ``benchmarks/bench_simulate.py``); it casts a VLP-16 scan against the
~140k-triangle town in a few milliseconds, so static and dynamic geometry are
both triangle meshes: one scene for the town, built once, and one small scene
for the moving cars and pedestrians, rebuilt per scan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lidarodom.sim.meshes import MATERIAL_ALBEDO, MATERIAL_RETRO

__all__ = ["Hits", "RayCaster", "cast_nearest"]


@dataclass
class Hits:
    """Nearest hit per ray: range (inf on a miss), material id and |cos| of the incidence angle."""

    range_m: np.ndarray  # float32 (N,)
    material: np.ndarray  # int16 (N,), -1 on a miss
    cos_incidence: np.ndarray  # float32 (N,)

    @property
    def albedo(self) -> np.ndarray:
        return np.where(self.material >= 0, MATERIAL_ALBEDO[self.material], 0.0).astype(np.float32)

    @property
    def retro(self) -> np.ndarray:
        return np.where(self.material >= 0, MATERIAL_RETRO[self.material], False)


class RayCaster:
    """An Embree scene over one triangle soup with a material per triangle."""

    def __init__(
        self, vertices: np.ndarray, faces: np.ndarray, materials: np.ndarray, azimuth_windows: np.ndarray | None = None
    ) -> None:
        """``azimuth_windows`` (K, 2): (centre, half width) [rad] of the world-frame ray azimuths
        that can hit this scene at all; rays outside them are not cast (small moving scenes)."""
        from embreex import mesh_construction, rtcore_scene

        self.n_triangles = len(faces)
        self.azimuth_windows = azimuth_windows
        self._materials = np.asarray(materials, np.int16)
        self._scene = None
        if self.n_triangles:
            self._scene = rtcore_scene.EmbreeScene()
            mesh_construction.TriangleMesh(
                scene=self._scene,
                vertices=np.ascontiguousarray(vertices, np.float32),
                indices=np.ascontiguousarray(faces, np.int32),
            )

    def cast(self, origins: np.ndarray, directions: np.ndarray, max_range: float) -> Hits:
        """Cast unit-direction rays (N, 3); hits beyond ``max_range`` count as misses."""
        n = len(origins)
        if self._scene is None or n == 0:
            return Hits(np.full(n, np.inf, np.float32), np.full(n, -1, np.int16), np.zeros(n, np.float32))
        o = np.ascontiguousarray(origins, np.float32)
        d = np.ascontiguousarray(directions, np.float32)
        res = self._scene.run(o, d, dists=np.full(n, max_range, np.float32), output=1)
        prim = res["primID"]
        hit = prim >= 0
        rng = np.where(hit, res["tfar"], np.inf).astype(np.float32)
        ng = res["Ng"]
        norm = np.sqrt(np.einsum("ij,ij->i", ng, ng))
        cos = np.abs(np.einsum("ij,ij->i", ng, d)) / np.maximum(norm, 1e-12)
        mat = np.where(hit, self._materials[np.maximum(prim, 0)], -1).astype(np.int16)
        return Hits(rng, mat, np.where(hit, cos, 0.0).astype(np.float32))


_WINDOW_BINS = 3600  # 0.1-degree azimuth bins for the window lookup


def _in_windows(azimuth: np.ndarray, windows: np.ndarray) -> np.ndarray:
    """Rays whose azimuth lies in any (centre, half width) window, via a 0.1-degree lookup table."""
    scale = _WINDOW_BINS / (2 * np.pi)
    lo = np.floor((windows[:, 0] - windows[:, 1]) * scale).astype(np.int64) - 1
    hi = np.ceil((windows[:, 0] + windows[:, 1]) * scale).astype(np.int64) + 1
    full = (hi - lo) >= _WINDOW_BINS
    diff = np.zeros(2 * _WINDOW_BINS + 1, np.int32)  # covers one wrap on either side
    lo_m = lo % _WINDOW_BINS
    np.add.at(diff, lo_m, 1)
    np.add.at(diff, lo_m + np.minimum(hi - lo, _WINDOW_BINS), -1)
    covered = np.cumsum(diff)[: 2 * _WINDOW_BINS]
    table = (covered[:_WINDOW_BINS] + covered[_WINDOW_BINS:]) > 0
    if np.any(full):
        table[:] = True
    bins = (np.mod(azimuth, 2 * np.pi) * scale).astype(np.int64) % _WINDOW_BINS
    return table[bins]


def cast_nearest(
    casters: list[RayCaster],
    origins: np.ndarray,
    directions: np.ndarray,
    max_range: float,
    ray_azimuth: np.ndarray | None = None,
) -> Hits:
    """Nearest hit over several scenes (the static town and the moving objects).

    ``ray_azimuth`` (world frame, rad) lets scenes with azimuth windows skip rays.
    """
    best = casters[0].cast(origins, directions, max_range)
    for caster in casters[1:]:
        if caster.n_triangles == 0:
            continue
        idx = None
        if caster.azimuth_windows is not None and ray_azimuth is not None:
            idx = np.flatnonzero(_in_windows(ray_azimuth, caster.azimuth_windows))
            if idx.size == 0:
                continue
            other = caster.cast(origins[idx], directions[idx], max_range)
        else:
            other = caster.cast(origins, directions, max_range)
            idx = np.arange(len(origins))
        closer = other.range_m < best.range_m[idx]
        sel = idx[closer]
        best.range_m[sel] = other.range_m[closer]
        best.material[sel] = other.material[closer]
        best.cos_incidence[sel] = other.cos_incidence[closer]
    return best

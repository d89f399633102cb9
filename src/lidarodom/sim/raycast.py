"""Ray casting against triangle meshes with Embree (through ``embreex``).

Embree was measured against vectorised analytic casting and a plain trimesh
query (see ``benchmarks/bench_simulate.py``); it casts a VLP-16 scan against the
~140k-triangle town in a few milliseconds, so static and dynamic geometry are
both triangle meshes: one scene for the town, built once, and one small scene
for the moving cars and pedestrians, rebuilt per scan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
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
        return Hits(*_hits_kernel(res["primID"], res["tfar"], res["Ng"], d, self._materials))


@numba.njit(cache=True)
def _hits_kernel(prim, tfar, ng, d, materials):
    """Range (inf on a miss), material (-1) and |cos incidence| (0) of Embree's output, in float32
    as the numpy expressions it replaced (``sqrt(Ng.Ng)``, ``|Ng.d| / max(norm, 1e-12)``)."""
    n = prim.shape[0]
    rng = np.full(n, np.inf, np.float32)
    mat = np.full(n, -1, np.int16)
    cos = np.zeros(n, np.float32)
    tiny = np.float32(1e-12)
    for i in range(n):
        p = prim[i]
        if p < 0:
            continue
        rng[i] = tfar[i]
        mat[i] = materials[p]
        norm = np.sqrt(ng[i, 0] * ng[i, 0] + ng[i, 1] * ng[i, 1] + ng[i, 2] * ng[i, 2])
        dot = ng[i, 0] * d[i, 0] + ng[i, 1] * d[i, 1] + ng[i, 2] * d[i, 2]
        cos[i] = np.abs(dot) / max(norm, tiny)
    return rng, mat, cos


_WINDOW_BINS = 3600  # 0.1-degree azimuth bins for the window lookup


def _window_table(windows: np.ndarray) -> np.ndarray:
    """Boolean (3600,): the 0.1-degree azimuth bins that any (centre, half width) window touches."""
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
    return table


@numba.njit(cache=True)
def _rays_in_table(azimuth, table):
    """Indices of the rays whose azimuth bin is set in ``table`` (one pass, no temporaries)."""
    n_bins = table.shape[0]
    scale = n_bins / (2 * np.pi)
    out = np.empty(azimuth.shape[0], np.int64)
    k = 0
    for i in range(azimuth.shape[0]):
        b = np.int64(np.mod(azimuth[i], 2 * np.pi) * scale) % n_bins
        if table[b]:
            out[k] = i
            k += 1
    return out[:k]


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
            idx = _rays_in_table(np.ascontiguousarray(ray_azimuth, np.float64), _window_table(caster.azimuth_windows))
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

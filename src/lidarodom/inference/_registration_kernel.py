"""The compiled inner loops of :mod:`lidarodom.inference.registration`: voxel picks and local planes (numba)."""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["local_planes", "voxel_first"]


@numba.njit(cache=True, nogil=True)
def voxel_first(xyz, voxel_m, r_min, r_max):  # pragma: no cover - compiled
    """Indices of the first point (in scan order) of each occupied voxel, among the finite in-range ones.

    Open addressing on the exact voxel key: no two voxels are merged, and the result does
    not depend on the hash.
    """
    n = xyz.shape[0]
    size = 1 << int(math.ceil(math.log2(2 * n + 2)))  # load factor at most 1/2
    mask = size - 1
    table = np.full(size, -1, np.int64)
    out = np.empty(n, np.int64)
    m = 0
    inv = 1.0 / voxel_m
    half = int(math.ceil(r_max * inv)) + 1  # cells lie within +-half of the sensor
    side = 2 * half + 1
    for i in range(n):
        x, y, z = np.float64(xyz[i, 0]), np.float64(xyz[i, 1]), np.float64(xyz[i, 2])
        r2 = x * x + y * y + z * z
        if not (r2 >= r_min * r_min and r2 <= r_max * r_max):  # NaN fails too
            continue
        cx, cy, cz = math.floor(x * inv) + half, math.floor(y * inv) + half, math.floor(z * inv) + half
        key = (int(cx) * side + int(cy)) * side + int(cz)
        h = ((key * 0x9E3779B1) ^ (key >> 15)) & mask
        while table[h] != -1 and table[h] != key:
            h = (h + 1) & mask
        if table[h] == -1:
            table[h] = key
            out[m] = i
            m += 1
    return out[:m]


@numba.njit(cache=True, nogil=True)
def local_planes(cloud, idx, flat_max, line_min, centroids, normals, plane):  # pragma: no cover - compiled
    """Centroid, unit normal and plane test of each neighbourhood ``cloud[idx[m]]``, written in place.

    Eigenvalues l0 <= l1 <= l2 of the covariance in closed form (Smith 1961), the normal
    as the longest cross product of two rows of ``C - l0 I``.  A plane has
    ``l0 <= flat_max * l1`` (thin) and ``l1 >= line_min * l2`` (not one scan ring).
    """
    k = idx.shape[1]
    for m in range(idx.shape[0]):
        mx = my = mz = 0.0
        for j in range(k):
            mx += cloud[idx[m, j], 0]
            my += cloud[idx[m, j], 1]
            mz += cloud[idx[m, j], 2]
        mx, my, mz = mx / k, my / k, mz / k
        a00 = a11 = a22 = a01 = a02 = a12 = 0.0
        for j in range(k):
            dx, dy, dz = cloud[idx[m, j], 0] - mx, cloud[idx[m, j], 1] - my, cloud[idx[m, j], 2] - mz
            a00 += dx * dx
            a11 += dy * dy
            a22 += dz * dz
            a01 += dx * dy
            a02 += dx * dz
            a12 += dy * dz
        centroids[m, 0], centroids[m, 1], centroids[m, 2] = mx, my, mz
        q = (a00 + a11 + a22) / 3.0
        b00, b11, b22 = a00 - q, a11 - q, a22 - q
        p = math.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)) / 6.0)
        if not p > 0.0:  # all k points coincide (or NaN): no plane
            plane[m] = False
            normals[m, 0], normals[m, 1], normals[m, 2] = 0.0, 0.0, 1.0
            continue
        det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02)
        phi = math.acos(min(max(det / (2.0 * p * p * p), -1.0), 1.0)) / 3.0
        l2 = q + 2.0 * p * math.cos(phi)
        l0 = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
        l1 = 3.0 * q - l2 - l0
        plane[m] = l0 <= flat_max * l1 and l1 >= line_min * l2
        r00, r11, r22 = a00 - l0, a11 - l0, a22 - l0
        best, nx, ny, nz = -1.0, 0.0, 0.0, 1.0
        for ux, uy, uz, vx, vy, vz in (
            (r00, a01, a02, a01, r11, a12),
            (r00, a01, a02, a02, a12, r22),
            (a01, r11, a12, a02, a12, r22),
        ):
            cx, cy, cz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
            c2 = cx * cx + cy * cy + cz * cz
            if c2 > best:
                best, nx, ny, nz = c2, cx, cy, cz
        inv = 1.0 / math.sqrt(best) if best > 0.0 else 0.0
        normals[m, 0], normals[m, 1], normals[m, 2] = nx * inv, ny * inv, nz * inv

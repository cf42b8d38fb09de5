"""Closed tubular surfaces by sweeping circular rings along a centreline, closed by a pole at each end.

Pure array construction shared by the `tube` and `stomach` primitives; the caller validates the result.
"""

from __future__ import annotations

import numpy as np

from .surface import FloatArray, IntArray


def ring_frames(tangents: FloatArray, up: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Normals and binormals, each (K, 3), of rings with unit `tangents` (K, 3) on a curve normal to `up`.

    For a planar centreline (the only kind used here) the frame `(n, b, t)` with `b = up` has no twist.
    """
    b = np.broadcast_to(up / np.linalg.norm(up), tangents.shape)
    n = np.cross(b, tangents)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return n, np.cross(tangents, n)


def hemisphere_rings(
    end: FloatArray, outward: FloatArray, radius: float, n_rings: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Centres (R, 3), radii (R,) and the pole (3,) of a hemispherical cap on a ring at `end`.

    `outward` is the unit direction the cap bulges towards; rings run from next to the end ring to the
    pole, at evenly spaced latitudes.
    """
    phi = 0.5 * np.pi * np.arange(1, n_rings + 1) / (n_rings + 1)
    centres = end + np.outer(radius * np.sin(phi), outward)
    return centres, radius * np.cos(phi), end + radius * outward


def sweep(
    centres: FloatArray,
    tangents: FloatArray,
    radii: FloatArray,
    poles: tuple[FloatArray, FloatArray],
    segments: int,
    up: FloatArray,
) -> tuple[FloatArray, IntArray]:
    """Vertices (K * segments + 2, 3) and outward faces of rings around `centres` (K, 3) closed by `poles`.

    Ring k holds vertices k * segments ... (k + 1) * segments - 1; the two poles are the last two vertices.
    `tangents` (K, 3) are unit vectors along the centreline, from the first pole towards the second.
    """
    k = centres.shape[0]
    n, b = ring_frames(tangents, up)
    theta = 2.0 * np.pi * np.arange(segments) / segments
    offsets = np.cos(theta)[None, :, None] * n[:, None, :] + np.sin(theta)[None, :, None] * b[:, None, :]
    rings = centres[:, None, :] + radii[:, None, None] * offsets
    vertices = np.vstack([rings.reshape(-1, 3), poles[0], poles[1]])

    ring = np.arange(k - 1)[:, None] * segments
    j = np.arange(segments)[None, :]
    a = ring + j
    b_ = ring + (j + 1) % segments
    c = b_ + segments
    d = a + segments
    # (a, b, c) walks around the ring then along the centreline: its normal is radial, i.e. outward.
    quads = np.stack([np.stack([a, b_, c], -1), np.stack([a, c, d], -1)], axis=2).reshape(-1, 3)
    first, last = k * segments, k * segments + 1
    jj = np.arange(segments)
    start_fan = np.stack([np.full(segments, first), (jj + 1) % segments, jj], axis=1)
    tail = (k - 1) * segments
    end_fan = np.stack([np.full(segments, last), tail + jj, tail + (jj + 1) % segments], axis=1)
    faces = np.vstack([start_fan, quads, end_fan]).astype(np.int64)
    return vertices.astype(np.float64), faces

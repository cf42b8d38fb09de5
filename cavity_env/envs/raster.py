"""Pixel-level drawing for :mod:`cavity_env.envs.render`: compiled triangle fill, discs, rings, thick
lines, and a tiny built-in bitmap font.

Why numba: it is already a core dependency and compiles the classic per-triangle bounding-box z-buffer
loop to a few microseconds per triangle, with no window system, GPU or new package. The alternatives
were worse here: pyrender fails on NumPy 2, matplotlib's 3-D axes sort faces per polygon and mis-order
concave organs, pyvista/vtk weigh ~565 MB, and OpenGL paths need a display or EGL.

Every loop runs serially in a fixed order without ``fastmath``, so the same input gives the same bytes
(frames are deterministic). Colours are float64 RGB in 0..1 in a ``(H, W, 3)`` C-contiguous buffer;
the depth buffer holds ``(H, W)`` float64 depths towards the camera (larger = nearer, ``-inf`` = empty).
Pixel ``(row, col)`` covers ``[col, col + 1) x [row, row + 1)``; its sample is its centre. Compilation
is lazy (first frame) and cached on disk (``cache=True``); ``cavity-env warmup`` compiles it ahead.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

OPTIONS: dict[str, Any] = {"cache": True, "error_model": "numpy"}
"""numba options: cached on disk; ``error_model="numpy"``: no test-and-raise branch on divisions."""


@nb.njit(**OPTIONS)  # type: ignore[misc]
def clear(color, depth, rgb):  # type: ignore[no-untyped-def]
    """Fill ``color`` (H, W, 3) with ``rgb`` and ``depth`` (H, W) with ``-inf`` (nothing drawn yet)."""
    for py in range(depth.shape[0]):
        for px in range(depth.shape[1]):
            depth[py, px] = -np.inf
            for k in range(3):
                color[py, px, k] = rgb[k]


@nb.njit(**OPTIONS)  # type: ignore[misc]
def vertex_normals(x, faces, out):  # type: ignore[no-untyped-def]
    """Area-weighted unit vertex normals of positions ``x`` (N, 3) into ``out`` (N, 3), as
    :func:`cavity_env.mesh.vertex_normals` defines them (summed face by face, in order); a vertex whose
    sum vanishes gets (0, 0, 0)."""
    out[:] = 0.0
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        u0, u1, u2 = x[b, 0] - x[a, 0], x[b, 1] - x[a, 1], x[b, 2] - x[a, 2]
        v0, v1, v2 = x[c, 0] - x[a, 0], x[c, 1] - x[a, 1], x[c, 2] - x[a, 2]
        n0, n1, n2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0  # length: twice the area
        for i in (a, b, c):
            out[i, 0] += n0
            out[i, 1] += n1
            out[i, 2] += n2
    for i in range(out.shape[0]):
        norm = np.sqrt(out[i, 0] * out[i, 0] + out[i, 1] * out[i, 1] + out[i, 2] * out[i, 2])
        inv = 1.0 / norm if norm > 0.0 else 0.0
        for k in range(3):
            out[i, k] *= inv


@nb.njit(**OPTIONS)  # type: ignore[misc]
def fill_triangles(screen, faces, rgb, color, depth):  # type: ignore[no-untyped-def]
    """Fill triangles with per-vertex colours (Gouraud), nearest surface wins.

    ``screen`` (N, 3): pixel x, pixel y, depth; ``faces`` (F, 3) int; ``rgb`` (N, 3) vertex colours;
    ``color`` (H, W, 3) and ``depth`` (H, W) are updated in place. Both sides of every face are drawn
    (no culling: a folded or inverted surface still shows). A pixel centre belongs to a triangle when
    its barycentric weights are all >= -1e-9 (shared edges are drawn by both sides; the strict depth
    test keeps the first). Each row visits only the span where the three weights can pass; faces are
    visited in order, so ties resolve the same way every time.
    """
    h, w = depth.shape
    eps = 1e-9
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        ax, ay, az = screen[a, 0], screen[a, 1], screen[a, 2]
        bx, by, bz = screen[b, 0], screen[b, 1], screen[b, 2]
        cx, cy, cz = screen[c, 0], screen[c, 1], screen[c, 2]
        area = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
        if not abs(area) >= 1e-12:  # degenerate on screen (or NaN)
            continue
        # clamped as floats first: a far-off vertex (1e30 px) must not overflow the int conversion
        x0 = int(max(np.floor(min(ax, bx, cx)), 0.0))
        x1 = int(min(np.ceil(max(ax, bx, cx)), w - 1.0))
        y0 = int(max(np.floor(min(ay, by, cy)), 0.0))
        y1 = int(min(np.ceil(max(ay, by, cy)), h - 1.0))
        if x0 > x1 or y0 > y1:
            continue
        # weights as linear functions of the pixel centre: l = gx * d[x] + gy * d[y] + d[c]
        inv = 1.0 / area
        l1x, l1y = (cy - ay) * inv, -(cx - ax) * inv
        l2x, l2y = -(by - ay) * inv, (bx - ax) * inv
        l1c = -(l1x * ax + l1y * ay)
        l2c = -(l2x * ax + l2y * ay)
        dz1, dz2 = bz - az, cz - az
        for py in range(y0, y1 + 1):
            gy = py + 0.5
            r1 = l1y * gy + l1c
            r2 = l2y * gy + l2c
            # the span of gx where l1, l2 and l0 = 1 - l1 - l2 are all >= -eps
            lo, hi = x0 + 0.5, x1 + 0.5
            for slope, offset in ((l1x, r1), (l2x, r2), (-l1x - l2x, 1.0 - r1 - r2)):
                if slope > 0.0:
                    lo = max(lo, (-eps - offset) / slope)
                elif slope < 0.0:
                    hi = min(hi, (-eps - offset) / slope)
                elif offset < -eps:
                    hi = lo - 1.0
            if not hi >= lo:
                continue
            start = max(x0, int(np.floor(lo - 0.5)))
            stop = min(x1, int(np.ceil(hi - 0.5)))
            for px in range(start, stop + 1):
                gx = px + 0.5
                l1 = l1x * gx + r1
                l2 = l2x * gx + r2
                l0 = 1.0 - l1 - l2
                if l0 < -eps or l1 < -eps or l2 < -eps:
                    continue
                z = az + l1 * dz1 + l2 * dz2
                if z > depth[py, px]:
                    depth[py, px] = z
                    for k in range(3):
                        color[py, px, k] = l0 * rgb[a, k] + l1 * rgb[b, k] + l2 * rgb[c, k]


@nb.njit(**OPTIONS)  # type: ignore[misc]
def to_rgb8(color, out):  # type: ignore[no-untyped-def]
    """``color`` (H, W, 3) in 0..1 as uint8 into ``out``: rounded, clipped to 0..255."""
    for py in range(color.shape[0]):
        for px in range(color.shape[1]):
            for k in range(3):
                value = color[py, px, k] * 255.0 + 0.5
                out[py, px, k] = np.uint8(min(max(value, 0.0), 255.0))


@nb.njit(**OPTIONS)  # type: ignore[misc]
def draw_capsules(color, ends, radii, rgb):  # type: ignore[no-untyped-def]
    """Draw P primitives in order on top of ``color``: each the set of pixels at distance ``d`` from the
    segment ``ends[p] = (ax, ay, bx, by)`` (px) with ``inner < d <= outer``, ``radii[p] = (outer, inner)``.

    A point segment with ``inner < 0`` is a disc, with ``inner >= 0`` a ring; a long one is a thick line
    with round caps. Edges are anti-aliased by pixel-centre distance (half a pixel each side), blending
    ``rgb[p]`` over what is there.
    """
    h, w = color.shape[0], color.shape[1]
    for p in range(ends.shape[0]):
        ax, ay, bx, by = ends[p, 0], ends[p, 1], ends[p, 2], ends[p, 3]
        outer, inner = radii[p, 0], radii[p, 1]
        if not (np.isfinite(ax + ay + bx + by) and np.isfinite(outer) and np.isfinite(inner)):
            continue
        reach = outer + 1.0
        x0 = int(max(np.floor(min(ax, bx) - reach), 0.0))
        x1 = int(min(np.ceil(max(ax, bx) + reach), w - 1.0))
        y0 = int(max(np.floor(min(ay, by) - reach), 0.0))
        y1 = int(min(np.ceil(max(ay, by) + reach), h - 1.0))
        dx, dy = bx - ax, by - ay
        length2 = dx * dx + dy * dy
        for py in range(y0, y1 + 1):
            gy = py + 0.5
            for px in range(x0, x1 + 1):
                gx = px + 0.5
                t = 0.0
                if length2 > 0.0:
                    t = min(max(((gx - ax) * dx + (gy - ay) * dy) / length2, 0.0), 1.0)
                ex, ey = gx - (ax + t * dx), gy - (ay + t * dy)
                d = np.sqrt(ex * ex + ey * ey)
                alpha = min(max(outer + 0.5 - d, 0.0), 1.0)
                if inner >= 0.0:
                    alpha *= min(max(d - inner + 0.5, 0.0), 1.0)
                if alpha <= 0.0:
                    continue
                for k in range(3):
                    color[py, px, k] = (1.0 - alpha) * color[py, px, k] + alpha * rgb[p, k]


# -- text ----------------------------------------------------------------------------------------------
GLYPH_WIDTH, GLYPH_HEIGHT = 5, 9
"""Cell of one glyph in font pixels: cap height 7 (rows 0-6), descenders in rows 7-8."""

ADVANCE = GLYPH_WIDTH + 1
"""Horizontal distance between glyph origins, font pixels."""

# Rows top to bottom separated by spaces, '#' = ink; fewer than 9 rows are padded below.
_FONT = {
    " ": ".....",
    "a": "..... ..... .###. ....# .#### #...# .####",
    "b": "#.... #.... ####. #...# #...# #...# ####.",
    "c": "..... ..... .#### #.... #.... #.... .####",
    "d": "....# ....# .#### #...# #...# #...# .####",
    "e": "..... ..... .###. #...# ##### #.... .###.",
    "f": "..##. .#... ####. .#... .#... .#... .#...",
    "g": "..... ..... .#### #...# #...# #...# .#### ....# .###.",
    "h": "#.... #.... ####. #...# #...# #...# #...#",
    "i": "..#.. ..... .##.. ..#.. ..#.. ..#.. .###.",
    "j": "...#. ..... ..##. ...#. ...#. ...#. ...#. #..#. .##..",
    "k": "#.... #.... #..#. #.#.. ##... #.#.. #..#.",
    "l": ".##.. ..#.. ..#.. ..#.. ..#.. ..#.. .###.",
    "m": "..... ..... ##.#. #.#.# #.#.# #.#.# #.#.#",
    "n": "..... ..... ####. #...# #...# #...# #...#",
    "o": "..... ..... .###. #...# #...# #...# .###.",
    "p": "..... ..... ####. #...# #...# #...# ####. #.... #....",
    "q": "..... ..... .#### #...# #...# #...# .#### ....# ....#",
    "r": "..... ..... #.##. ##..# #.... #.... #....",
    "s": "..... ..... .#### #.... .###. ....# ####.",
    "t": ".#... .#... ####. .#... .#... .#..# ..##.",
    "u": "..... ..... #...# #...# #...# #..## .##.#",
    "v": "..... ..... #...# #...# #...# .#.#. ..#..",
    "w": "..... ..... #...# #.#.# #.#.# #.#.# .#.#.",
    "x": "..... ..... #...# .#.#. ..#.. .#.#. #...#",
    "y": "..... ..... #...# #...# #...# #...# .#### ....# .###.",
    "z": "..... ..... ##### ...#. ..#.. .#... #####",
    "0": ".###. #...# #..## #.#.# ##..# #...# .###.",
    "1": "..#.. .##.. ..#.. ..#.. ..#.. ..#.. .###.",
    "2": ".###. #...# ....# ...#. ..#.. .#... #####",
    "3": "##### ...#. ..#.. ...#. ....# #...# .###.",
    "4": "...#. ..##. .#.#. #..#. ##### ...#. ...#.",
    "5": "##### #.... ####. ....# ....# #...# .###.",
    "6": "..##. .#... #.... ####. #...# #...# .###.",
    "7": "##### ....# ...#. ..#.. .#... .#... .#...",
    "8": ".###. #...# #...# .###. #...# #...# .###.",
    "9": ".###. #...# #...# .#### ....# ...#. .##..",
    ".": "..... ..... ..... ..... ..... .##.. .##..",
    ",": "..... ..... ..... ..... ..... .##.. .##.. ..#.. .#...",
    "-": "..... ..... ..... .###. ..... ..... .....",
    "+": "..... ..#.. ..#.. ##### ..#.. ..#.. .....",
    ":": "..... .##.. .##.. ..... .##.. .##.. .....",
    "/": "....# ....# ...#. ..#.. .#... #.... #....",
    "<": "...#. ..#.. .#... #.... .#... ..#.. ...#.",
    ">": ".#... ..#.. ...#. ....# ...#. ..#.. .#...",
    "=": "..... ..... ##### ..... ##### ..... .....",
    "(": "...#. ..#.. .#... .#... .#... ..#.. ...#.",
    ")": ".#... ..#.. ...#. ...#. ...#. ..#.. .#...",
    "%": "##... ##..# ...#. ..#.. .#... #..## ...##",
}


def _glyph(rows: str) -> NDArray[np.bool_]:
    grid = [[ch == "#" for ch in row] for row in rows.split()]
    grid += [[False] * GLYPH_WIDTH] * (GLYPH_HEIGHT - len(grid))
    return np.array(grid, dtype=bool)


GLYPHS: dict[str, NDArray[np.bool_]] = {ch: _glyph(rows) for ch, rows in _FONT.items()}
"""The font: character -> (9, 5) bool ink mask. Lower case, digits and a little punctuation."""


def text_mask(text: str, scale: int = 1) -> NDArray[np.bool_]:
    """Ink mask of one line of ``text``, (9 s, (6 n - 1) s) for n characters and scale s (upper case is
    drawn as lower case; a character outside :data:`GLYPHS` is an error)."""
    chars = text.lower()
    missing = sorted({ch for ch in chars if ch not in GLYPHS})
    if missing:
        raise ValueError(f"text_mask: no glyph for {''.join(missing)!r}")
    width = max(ADVANCE * len(chars) - 1, 0)
    mask = np.zeros((GLYPH_HEIGHT, width), dtype=bool)
    for i, ch in enumerate(chars):
        mask[:, ADVANCE * i : ADVANCE * i + GLYPH_WIDTH] = GLYPHS[ch]
    return np.repeat(np.repeat(mask, scale, axis=0), scale, axis=1)


def stamp(color: FloatArray, mask: NDArray[np.bool_], row: int, col: int, rgb: FloatArray) -> None:
    """Paint ``rgb`` where ``mask`` is set, its top-left corner at pixel (row, col), clipped to the frame."""
    h, w = color.shape[:2]
    r0, c0 = max(row, 0), max(col, 0)
    r1, c1 = min(row + mask.shape[0], h), min(col + mask.shape[1], w)
    if r0 >= r1 or c0 >= c1:
        return
    color[r0:r1, c0:c1][mask[r0 - row : r1 - row, c0 - col : c1 - col]] = rgb


def shade_box(
    color: FloatArray, row: int, col: int, height: int, width: int, rgb: FloatArray, alpha: float
) -> None:
    """Blend ``rgb`` with opacity ``alpha`` over a rectangle, clipped to the frame."""
    h, w = color.shape[:2]
    r0, c0 = max(row, 0), max(col, 0)
    r1, c1 = min(row + height, h), min(col + width, w)
    if r0 < r1 and c0 < c1:
        tile = color[r0:r1, c0:c1]
        tile *= 1.0 - alpha
        tile += alpha * rgb

"""Headless rendering of the reach task: what a frame shows, drawn by the compiled rasteriser.

Deterministic (no GPU, no window system, no global state; the same state gives the same bytes): a
Gouraud-shaded surface under a fixed orthographic camera, support vertices in grey; each goal marker
as a green ring (pale while it lies just inside the surface, as the goal of a dent still to make
does), each visible current marker as a blue disc, a thin line from the marker to its goal; probe
forces as red arrows that end at the contact, idle probe sites as grey discs. Sizes are fractions of
the frame. An overlay reports the goal error in mm (green once it is below the success threshold),
the step when the caller passes it, ``unstable`` after a diverged step, and a legend on frames of
:data:`LEGEND_MIN_PX` and more.

Pixels come from :mod:`cavity_env.envs.raster` (numba: a per-triangle bounding-box z-buffer loop, and
anti-aliased discs, rings and lines; why numba there). Measured in one run each (old and new
interleaved, two rounds, median per frame) on a shared 2-core VM, 320 x 320, one env after a push, the
NumPy z-buffer with a Python loop over faces this replaced -> this one: at load ~1.4, ``sphere`` (320
faces, ~43k surface pixels) 61-68 ms -> 1.76 ms (35-39x), ``stomach`` (576 faces) 74 ms -> 1.43 ms
(52x); at load ~2.9, sphere 103-109 ms -> 1.8 ms (56-60x), stomach 156-163 ms -> 2.0-2.2 ms (72-81x).
One env step took 0.8-1.0 ms. Of a sphere frame, the triangle fill is ~0.5 ms; the rest is NumPy glue
for the marks (~0.3 ms), the overlay (~0.2 ms), clearing and the uint8 conversion (~0.3 ms).

Only :meth:`Renderer.show` (``"human"`` mode) imports matplotlib.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from cavity_env.envs import raster

Image = NDArray[np.uint8]

BACKGROUND = np.array([0.96, 0.96, 0.97])
TISSUE = np.array([0.86, 0.52, 0.50])
SUPPORT = np.array([0.55, 0.56, 0.62])
GOAL = np.array([0.10, 0.65, 0.25])
GOAL_INSIDE = np.array([0.62, 0.85, 0.66])
MARKER = np.array([0.15, 0.25, 0.75])
LINK = np.array([0.20, 0.20, 0.24])
ARROW = np.array([0.85, 0.10, 0.10])
PROBE_IDLE = np.array([0.35, 0.35, 0.35])
TOOL = np.array([0.45, 0.47, 0.55])
TOOL_UNSAFE = np.array([0.80, 0.35, 0.10])
TEXT = np.array([0.12, 0.12, 0.14])
PANEL = np.array([1.0, 1.0, 1.0])

VIEW_DIRECTION = np.array([0.55, -0.75, 0.38])
"""From the scene centre towards the camera (front-right, slightly above)."""
LIGHT_DIRECTION = np.array([0.3, -0.5, 0.8])

MARKER_RADIUS = 0.011
"""Radius of a current-marker disc, as a fraction of the frame's shorter side."""
GOAL_RADIUS = 0.018
"""Outer radius of a goal ring, fraction of the shorter side."""
GOAL_RING = 0.006
"""Width of a goal ring, fraction of the shorter side."""
LINK_WIDTH = 0.005
"""Width of the marker-to-goal line, fraction of the shorter side."""
ARROW_WIDTH = 0.010
"""Width of a force arrow's shaft, fraction of the shorter side."""
PROBE_RADIUS = 0.014
"""Radius of an idle probe site's disc, fraction of the shorter side."""
LEGEND_MIN_PX = 160
"""Shorter side (px) from which the frame carries a legend."""

VISIBLE_GAP = 0.03
"""A point at most this far (in bounding radii) behind the drawn surface counts as on it (visible)."""
INSIDE_GAP = 0.5
"""A goal up to this far behind the surface is drawn pale (a dent still to make); farther: hidden."""


def _unit(v: NDArray[Any]) -> NDArray[np.float64]:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


class Renderer:
    """Draws frames of one env of a batch; holds only the camera and frame size."""

    def __init__(self, task: Any, width: int = 320, height: int = 320) -> None:
        if width < 16 or height < 16:
            raise ValueError(f"render size {width}x{height}: each side must be >= 16 pixels")
        self.task = task
        self.width, self.height = int(width), int(height)
        rest = task.model.rest_positions.astype(np.float64)
        self.centre = rest.mean(axis=0)
        forward = _unit(VIEW_DIRECTION)
        right = _unit(np.cross(np.array([0.0, 0.0, 1.0]), forward))
        up = np.cross(forward, right)
        self.basis = np.stack([right, up, forward])  # rows: screen x, screen y, depth towards camera
        self.light = _unit(LIGHT_DIRECTION)
        radius = task.model.bounding_radius
        self.pixels_per_m = 0.5 * min(self.width, self.height) / (1.35 * radius)
        self.radius = radius
        self.faces = np.ascontiguousarray(task.model.faces, dtype=np.int64)
        self.vertex_rgb = np.where(np.asarray(task.model.pinned)[:, None], SUPPORT, TISSUE)
        side = min(self.width, self.height)
        self.px = {
            name: max(fraction * side, least)
            for name, fraction, least in (
                ("marker", MARKER_RADIUS, 1.5),
                ("goal", GOAL_RADIUS, 2.5),
                ("ring", GOAL_RING, 1.0),
                ("link", LINK_WIDTH, 1.0),
                ("arrow", ARROW_WIDTH, 1.5),
                ("probe", PROBE_RADIUS, 2.0),
            )
        }
        """Sizes of the drawn marks in pixels (radii and widths): the fractions above, never below a
        legible minimum on small frames."""
        self.text_scale = max(1, side // 240)
        """Font pixels per glyph pixel (the 5 x 9 font is 9 px tall at scale 1)."""
        self._legend: tuple[int, NDArray[np.float64]] | None = None
        self._figure: Any = None

    @property
    def legend_height(self) -> int:
        """Rows of the legend strip at the bottom of the frame (0 below :data:`LEGEND_MIN_PX`)."""
        return (
            (raster.GLYPH_HEIGHT + 6) * self.text_scale
            if min(self.width, self.height) >= LEGEND_MIN_PX
            else 0
        )

    def project(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Screen coordinates (px x, px y, depth m towards the camera) of points (..., 3) in m."""
        cam = (points - self.centre) @ self.basis.T
        sx = 0.5 * self.width + cam[..., 0] * self.pixels_per_m
        sy = 0.5 * self.height - cam[..., 1] * self.pixels_per_m
        return np.stack([sx, sy, cam[..., 2]], axis=-1)

    def goal_positions(self, batch: Any, env: int = 0) -> NDArray[np.float64]:
        """World positions (M, 3), m, of env ``env``'s goal markers (rest position + goal displacement)."""
        task = self.task
        rest = task.model.rest_positions.astype(np.float64)[task.markers]
        return rest + np.asarray(batch.desired[env], dtype=np.float64).reshape(-1, 3) * task.length_scale_m

    def overlay_lines(self, batch: Any, env: int = 0, step: int | None = None) -> list[str]:
        """The overlay's text, top to bottom: the goal error, the step (when given), ``unstable``.

        ``goal error 3.21 mm`` where it fits the frame's width, else the shorter ``3.21 mm``.
        """
        error_mm = 1e3 * float(self.task.goal_error_m(batch.achieved[env], batch.desired[env]))
        value = f"{error_mm:.2f} mm" if error_mm < 100.0 else f"{error_mm:.0f} mm"
        lines = [f"goal error {value}"]
        if step is not None:
            lines.append(f"step {int(step)}")
        if bool(np.asarray(batch.unstable)[env]):
            lines.append("unstable")
        room = (self.width - 6 * self.text_scale) // (raster.ADVANCE * self.text_scale)
        if len(lines[0]) > room:
            lines[0] = value
        return lines

    def draw(self, batch: Any, env: int = 0, step: int | None = None) -> Image:
        """One RGB frame (H, W, 3) uint8 of env ``env`` of a :class:`~cavity_env.envs.core.Batch`.

        ``step``: the env's step count, shown in the overlay when given (the batch does not count steps).
        """
        x = np.ascontiguousarray(batch.physics.x[env], dtype=np.float64)
        color = np.empty((self.height, self.width, 3))
        depth = np.empty((self.height, self.width))
        raster.clear(color, depth, BACKGROUND)
        normals = np.empty_like(x)
        raster.vertex_normals(x, self.faces, normals)
        shade = 0.35 + 0.65 * np.abs(normals @ self.light)
        screen = np.ascontiguousarray(self.project(x))
        raster.fill_triangles(screen, self.faces, self.vertex_rgb * shade[:, None], color, depth)
        raster.draw_capsules(color, *self._marks(batch, env, x, screen, depth))
        self._overlay(color, batch, env, step)
        frame = np.empty((self.height, self.width, 3), dtype=np.uint8)
        raster.to_rgb8(color, frame)
        return frame

    def _marks(
        self,
        batch: Any,
        env: int,
        x: NDArray[np.float64],
        screen: NDArray[np.float64],
        depth: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Ends (P, 4), radii (P, 2) and colours (P, 3) of the lines, rings, discs and arrows, in the order
        drawn: marker-to-goal lines, goal rings, marker discs, probes."""
        task, px = self.task, self.px
        goal = self.project(self.goal_positions(batch, env))
        mark = screen[task.markers]
        goal_gap, mark_gap = self._gap(goal, depth), self._gap(mark, depth)
        near, inside = VISIBLE_GAP * self.radius, INSIDE_GAP * self.radius
        goal_shown, mark_shown = goal_gap <= inside, mark_gap <= near
        linked = goal_shown | mark_shown
        ends = [
            np.hstack([mark[linked, :2], goal[linked, :2]]),
            np.repeat(goal[goal_shown, :2], 2, axis=0).reshape(-1, 4),
            np.repeat(mark[mark_shown, :2], 2, axis=0).reshape(-1, 4),
        ]
        radii = [
            np.tile([0.5 * px["link"], -1.0], (int(linked.sum()), 1)),
            np.tile([px["goal"], px["goal"] - px["ring"]], (int(goal_shown.sum()), 1)),
            np.tile([px["marker"], -1.0], (int(mark_shown.sum()), 1)),
        ]
        rgbs = [
            np.tile(LINK, (int(linked.sum()), 1)),
            np.where((goal_gap[goal_shown] <= near)[:, None], GOAL, GOAL_INSIDE),
            np.tile(MARKER, (int(mark_shown.sum()), 1)),
        ]
        if hasattr(batch, "tool_position"):
            self._tool_marks(batch, env, ends, radii, rgbs)
        else:
            self._probe_marks(batch, env, x, screen, ends, radii, rgbs)
        return np.concatenate(ends), np.concatenate(radii), np.concatenate(rgbs)

    def _probe_marks(
        self,
        batch: Any,
        env: int,
        x: NDArray[np.float64],
        screen: NDArray[np.float64],
        ends: list[NDArray[np.float64]],
        radii: list[NDArray[np.float64]],
        rgbs: list[NDArray[np.float64]],
    ) -> None:
        """Each force probe: an arrow of its force ending at its site, or a grey disc while idle."""
        task, px = self.task, self.px
        f_max = task.scene.probes.max_force_n
        for k, site in enumerate(np.asarray(batch.sites[env])):
            force = np.asarray(batch.forces[env, k], dtype=np.float64)
            tip = screen[site, :2]
            if float(np.linalg.norm(force)) / f_max < 1e-6:
                ends.append(np.array([[*tip, *tip]]))
                radii.append(np.array([[px["probe"], -1.0]]))
                rgbs.append(PROBE_IDLE[None])
                continue
            tail = self.project(x[site] - force / f_max * 0.6 * self.radius)[:2]
            strokes = self._arrow(tail, tip)
            ends.append(strokes)
            radii.append(np.tile([0.5 * px["arrow"], -1.0], (len(strokes), 1)))
            rgbs.append(np.tile(ARROW, (len(strokes), 1)))

    def _tool_marks(
        self,
        batch: Any,
        env: int,
        ends: list[NDArray[np.float64]],
        radii: list[NDArray[np.float64]],
        rgbs: list[NDArray[np.float64]],
    ) -> None:
        """Each tool: its ball (and shaft) to scale, orange while its force is above the safe limit, and
        an arrow of the force it applies to the tissue from its tip (length: force over safe limit)."""
        task, px = self.task, self.px
        spec = task.tools
        axis = task.frame[0]
        safe = spec.safe_force_n
        length = spec.length_m if spec.shape == "capsule" else 0.0
        radius_px = max(spec.radius_m * self.pixels_per_m, px["probe"])
        for k in range(task.n_tools):
            tip = np.asarray(batch.tool_position[env, k], dtype=np.float64)
            force = -np.asarray(batch.tool_force[env, k], dtype=np.float64)  # on the tissue
            a, b = self.project(tip)[:2], self.project(tip + length * axis)[:2]
            ends.append(np.array([[*a, *b]]))
            radii.append(np.array([[radius_px, -1.0]]))
            unsafe = float(np.linalg.norm(force)) > safe
            rgbs.append((TOOL_UNSAFE if unsafe else TOOL)[None])
            if float(np.linalg.norm(force)) / safe < 1e-3:
                continue
            head = self.project(tip + force / safe * 0.6 * self.radius)[:2]
            strokes = self._arrow(a, head)
            ends.append(strokes)
            radii.append(np.tile([0.5 * px["arrow"], -1.0], (len(strokes), 1)))
            rgbs.append(np.tile(ARROW, (len(strokes), 1)))

    @staticmethod
    def _gap(screen: NDArray[np.float64], depth: NDArray[np.float64]) -> NDArray[np.float64]:
        """How far (m) each screen point lies behind the drawn surface at its pixel (inf off the frame)."""
        h, w = depth.shape
        px, py = np.floor(screen[:, 0]), np.floor(screen[:, 1])
        on = (px >= 0) & (px < w) & (py >= 0) & (py < h)
        cols, rows = np.clip(px, 0, w - 1).astype(int), np.clip(py, 0, h - 1).astype(int)
        surface = depth[rows, cols]  # -inf where no surface was drawn
        return np.where(on, surface - screen[:, 2], np.inf)

    def _arrow(self, tail: NDArray[np.float64], tip: NDArray[np.float64]) -> NDArray[np.float64]:
        """Segments (S, 4), px: the shaft and the two strokes of the head of an arrow ending at ``tip``."""
        shaft = tip - tail
        length = float(np.linalg.norm(shaft))
        if length < 1.0:
            return np.array([[*tip, *tip]])
        u = shaft / length
        n = np.array([-u[1], u[0]])
        head = min(4.0 * self.px["arrow"], 0.4 * length)
        return np.array(
            [
                [*tail, *tip],
                [*tip, *(tip - head * u + 0.5 * head * n)],
                [*tip, *(tip - head * u - 0.5 * head * n)],
            ]
        )

    def _overlay(self, color: NDArray[np.float64], batch: Any, env: int, step: int | None) -> None:
        """Text top left (goal error, step, unstable) and, on large enough frames, a legend at the bottom."""
        s = self.text_scale
        pad, line_h = 3 * s, (raster.GLYPH_HEIGHT + 2) * s
        lines = self.overlay_lines(batch, env, step)
        masks = [raster.text_mask(line, s) for line in lines]
        width = max(mask.shape[1] for mask in masks)
        raster.shade_box(color, 0, 0, 2 * pad + line_h * len(lines) - 2 * s, 2 * pad + width, PANEL, 0.75)
        error_m = self.task.goal_error_m(batch.achieved[env], batch.desired[env])
        unstable = np.asarray(batch.unstable)[env : env + 1]
        desired = batch.desired[env : env + 1]
        reached = bool(self.task.is_success(np.asarray([error_m]), unstable, desired)[0])
        for i, mask in enumerate(masks):
            rgb = GOAL if i == 0 and reached else ARROW if lines[i] == "unstable" else TEXT
            raster.stamp(color, mask, pad + i * line_h, pad, rgb)
        if min(self.width, self.height) >= LEGEND_MIN_PX:
            if self._legend is None:
                self._legend = self._draw_legend()
            row, patch = self._legend
            color[row : row + patch.shape[0], : patch.shape[1]] = patch

    def _draw_legend(self) -> tuple[int, NDArray[np.float64]]:
        """The legend strip (its top row, its pixels): goal ring, marker disc, force arrow, each with its
        word, on an opaque panel in the bottom-left corner (the same on every frame, so drawn once)."""
        s, px = self.text_scale, self.px
        height = self.legend_height
        icon = 2.0 * px["goal"] + 2.0
        entries = (("goal", GOAL), ("marker", MARKER), ("force", ARROW))
        words = [raster.text_mask(word, s) for word, _ in entries]
        width = int(np.ceil(4 * s + sum(icon + 3 * s + w.shape[1] + 8 * s for w in words)))
        patch = np.empty((height, min(width, self.width), 3))
        patch[:] = BACKGROUND
        raster.shade_box(patch, 0, 0, height, width, PANEL, 0.75)
        text_row = 2 * s
        centre_y = text_row + 3.5 * s
        col = 4.0 * s
        ends, radii = [], []
        for (word, _), mask in zip(entries, words, strict=True):
            cx = col + 0.5 * icon
            if word == "goal":
                ends.append([cx, centre_y, cx, centre_y])
                radii.append([px["goal"], px["goal"] - px["ring"]])
            elif word == "marker":
                ends.append([cx, centre_y, cx, centre_y])
                radii.append([px["marker"], -1.0])
            else:
                ends.append([col, centre_y, col + icon, centre_y])
                radii.append([0.5 * px["arrow"], -1.0])
            col += icon + 3 * s
            raster.stamp(patch, mask, text_row, round(col), TEXT)
            col += mask.shape[1] + 8 * s
        rgbs = np.array([rgb for _, rgb in entries])
        raster.draw_capsules(patch, np.array(ends), np.array(radii), rgbs)
        return self.height - height, patch

    def show(self, frame: Image) -> None:
        """Show ``frame`` in a matplotlib window (``"human"`` mode)."""
        import matplotlib
        import matplotlib.pyplot as plt

        if matplotlib.get_backend().lower() in ("agg", "pdf", "ps", "svg", "cairo", "template"):
            raise RuntimeError(
                f"render_mode='human': matplotlib backend {matplotlib.get_backend()!r} cannot open a window;"
                " install a GUI backend (e.g. tkinter) or use render_mode='rgb_array'"
            )
        if self._figure is None:
            self._figure, ax = plt.subplots()
            ax.set_axis_off()
            self._image = ax.imshow(frame)
        else:
            self._image.set_data(frame)
        plt.pause(1.0 / 60.0)

    def close(self) -> None:
        """Close the window, if one was opened."""
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
            self._figure = None

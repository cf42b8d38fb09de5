"""Headless rendering of the reach task: a small NumPy z-buffer rasteriser.

Deterministic (no GPU, no window system, no global state): a Gouraud-shaded surface under a fixed
orthographic camera, support vertices in grey, goal markers as green dots (pale while they lie just
inside the surface, as the goal of a dent still to make does), visible current markers as blue dots,
probe forces as red arrows that end at the contact. A NumPy rasteriser because matplotlib's 3-D
axes sort faces wrongly on concave organs and OpenGL paths need a display or EGL. Only
:meth:`Renderer.show` (``"human"`` mode) imports matplotlib.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from cavity_env.envs.task import Task
from cavity_env.mesh import vertex_normals

Image = NDArray[np.uint8]

BACKGROUND = np.array([0.96, 0.96, 0.97])
TISSUE = np.array([0.86, 0.52, 0.50])
SUPPORT = np.array([0.55, 0.56, 0.62])
GOAL = np.array([0.10, 0.65, 0.25])
GOAL_INSIDE = np.array([0.62, 0.85, 0.66])
MARKER = np.array([0.15, 0.25, 0.75])
ARROW = np.array([0.85, 0.10, 0.10])
PROBE_IDLE = np.array([0.35, 0.35, 0.35])

VIEW_DIRECTION = np.array([0.55, -0.75, 0.38])
"""From the scene centre towards the camera (front-right, slightly above)."""
LIGHT_DIRECTION = np.array([0.3, -0.5, 0.8])


def _unit(v: NDArray[Any]) -> NDArray[np.float64]:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


class Renderer:
    """Draws frames of one env of a batch; holds only the camera and frame size."""

    def __init__(self, task: Task, width: int = 320, height: int = 320) -> None:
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
        self._figure: Any = None

    def project(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Screen coordinates (px x, px y, depth m towards the camera) of points (..., 3) in m."""
        cam = (points - self.centre) @ self.basis.T
        sx = 0.5 * self.width + cam[..., 0] * self.pixels_per_m
        sy = 0.5 * self.height - cam[..., 1] * self.pixels_per_m
        return np.stack([sx, sy, cam[..., 2]], axis=-1)

    def draw(self, batch: Any, env: int = 0) -> Image:
        """One RGB frame (H, W, 3) uint8 of env ``env`` of a :class:`~cavity_env.envs.core.Batch`."""
        task = self.task
        model = task.model
        x = np.asarray(batch.physics.x[env], dtype=np.float64)
        color = np.broadcast_to(BACKGROUND, (self.height, self.width, 3)).copy()
        depth = np.full((self.height, self.width), -np.inf)
        vertex_rgb = np.where(np.asarray(model.pinned)[:, None], SUPPORT, TISSUE)
        normals = vertex_normals(x, model.faces)
        shade = 0.35 + 0.65 * np.abs(normals @ self.light)
        self._raster(self.project(x), model.faces, vertex_rgb * shade[:, None], color, depth)

        rest = model.rest_positions.astype(np.float64)
        marks = task.markers
        goal_pos = rest[marks] + batch.desired[env].astype(np.float64).reshape(-1, 3) * task.length_scale_m
        # a goal just under the visible surface (a dent still to make) is pale; on the far side: not drawn
        goal_screen, goal_gap = self._behind(self.project(goal_pos), depth)
        self._dots(goal_screen[goal_gap <= 0.03 * self.radius], 3.0, GOAL, color)
        self._dots(
            goal_screen[(goal_gap > 0.03 * self.radius) & (goal_gap <= 0.5 * self.radius)],
            3.0,
            GOAL_INSIDE,
            color,
        )
        mark_screen, mark_gap = self._behind(self.project(x[marks]), depth)
        self._dots(mark_screen[mark_gap <= 0.03 * self.radius], 2.0, MARKER, color)

        f_max = task.scene.probes.max_force_n
        for k, site in enumerate(batch.sites[env]):
            force = np.asarray(batch.forces[env, k], dtype=np.float64)
            tip = x[site]
            size = float(np.linalg.norm(force)) / f_max
            if size < 1e-6:
                self._dots(self.project(tip[None]), 3.0, PROBE_IDLE, color)
                continue
            tail = tip - force / f_max * 0.6 * self.radius
            self._arrow(self.project(tail)[:2], self.project(tip)[:2], color)
        return np.asarray(np.clip(color * 255.0 + 0.5, 0, 255), dtype=np.uint8)

    def _raster(
        self,
        screen: NDArray[np.float64],
        faces: NDArray[np.int64],
        rgb: NDArray[np.float64],
        color: NDArray[np.float64],
        depth: NDArray[np.float64],
    ) -> None:
        """Fill triangles with per-vertex colours, nearest surface wins (larger depth = nearer)."""
        h, w = depth.shape
        for face in faces:
            p = screen[face]
            x0, x1 = max(int(np.floor(p[:, 0].min())), 0), min(int(np.ceil(p[:, 0].max())), w - 1)
            y0, y1 = max(int(np.floor(p[:, 1].min())), 0), min(int(np.ceil(p[:, 1].max())), h - 1)
            if x0 > x1 or y0 > y1:
                continue
            area = (p[1, 0] - p[0, 0]) * (p[2, 1] - p[0, 1]) - (p[2, 0] - p[0, 0]) * (p[1, 1] - p[0, 1])
            if abs(area) < 1e-12:
                continue
            gx, gy = np.meshgrid(np.arange(x0, x1 + 1) + 0.5, np.arange(y0, y1 + 1) + 0.5)
            l1 = ((p[2, 0] - p[0, 0]) * (gy - p[0, 1]) - (p[2, 1] - p[0, 1]) * (gx - p[0, 0])) / -area
            l2 = ((p[1, 0] - p[0, 0]) * (gy - p[0, 1]) - (p[1, 1] - p[0, 1]) * (gx - p[0, 0])) / area
            l0 = 1.0 - l1 - l2
            inside = (l0 >= -1e-9) & (l1 >= -1e-9) & (l2 >= -1e-9)
            z = l0 * p[0, 2] + l1 * p[1, 2] + l2 * p[2, 2]
            tile = depth[y0 : y1 + 1, x0 : x1 + 1]
            win = inside & (z > tile)
            if not win.any():
                continue
            tile[win] = z[win]
            shaded = (
                l0[..., None] * rgb[face[0]] + l1[..., None] * rgb[face[1]] + l2[..., None] * rgb[face[2]]
            )
            color[y0 : y1 + 1, x0 : x1 + 1][win] = shaded[win]

    @staticmethod
    def _behind(
        screen: NDArray[np.float64], depth: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Points on the frame, and how far (m) each lies behind the drawn surface at its pixel."""
        h, w = depth.shape
        px, py = np.floor(screen[:, 0]).astype(int), np.floor(screen[:, 1]).astype(int)
        on = (px >= 0) & (px < w) & (py >= 0) & (py < h)
        surface = depth[py.clip(0, h - 1), px.clip(0, w - 1)]  # -inf where no surface was drawn
        gap = np.where(on, surface - screen[:, 2], np.inf)
        return screen, gap

    def _dots(
        self,
        screen: NDArray[np.float64],
        radius_px: float,
        rgb: NDArray[np.float64],
        color: NDArray[np.float64],
    ) -> None:
        """Filled discs of ``rgb`` at screen points (..., >= 2), drawn on top."""
        h, w = color.shape[:2]
        r = int(np.ceil(radius_px))
        oy, ox = np.mgrid[-r : r + 1, -r : r + 1]
        disc = ox**2 + oy**2 <= radius_px**2
        for point in screen:
            cx, cy = int(np.floor(point[0])), int(np.floor(point[1]))
            px, py = (cx + ox)[disc], (cy + oy)[disc]
            keep = (px >= 0) & (px < w) & (py >= 0) & (py < h)
            color[py[keep], px[keep]] = rgb

    def _arrow(self, tail: NDArray[np.float64], tip: NDArray[np.float64], color: NDArray[np.float64]) -> None:
        """A thick line from ``tail`` to ``tip`` with a head at ``tip``, drawn on top."""
        shaft = tip - tail
        length = float(np.linalg.norm(shaft))
        if length < 1.0:
            return
        u = shaft / length
        n = np.array([-u[1], u[0]])
        head = min(8.0, 0.4 * length)
        segments = [
            (tail, tip),
            (tip, tip - head * u + 0.5 * head * n),
            (tip, tip - head * u - 0.5 * head * n),
        ]
        for a, b in segments:
            t = np.linspace(0.0, 1.0, max(2, int(2 * np.linalg.norm(b - a))))
            pts = a + t[:, None] * (b - a)
            self._dots(pts, 1.2, ARROW, color)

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

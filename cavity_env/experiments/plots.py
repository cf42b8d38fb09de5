"""Figures of the press-release experiment (matplotlib, Agg backend, imported only when drawing).

The mesh snapshots are cross-sections: the deformed surface cut by the plane that holds the press
direction and passes through the pressed patch, drawn as exact triangle-plane intersection segments.
A 2D section is exact and readable on concave shapes, where matplotlib's 3D painter sorts faces wrongly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cavity_env.arrays import FloatArray, IntArray
from cavity_env.experiments.press_release import (
    PLAIN,
    SHAPE_PRESERVING,
    VARIANTS,
    PressReleaseResult,
    PressSetup,
)
from cavity_env.experiments.studies import IntegratorStudy, SweepResult
from cavity_env.experiments.summary import RECOVERY_THRESHOLD

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

COLORS = {PLAIN: "tab:red", SHAPE_PRESERVING: "tab:blue"}
LABELS = {PLAIN: "(a) plain", SHAPE_PRESERVING: "(b) shape-preserving"}
_EDGES = ((0, 1), (1, 2), (2, 0))


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def section_frame(setup: PressSetup) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Origin (the patch centroid at rest), horizontal axis u and vertical axis w (= -press direction)."""
    rest = setup.model.rest_positions.astype(np.float64)
    d = setup.direction
    origin = rest[setup.patch].mean(axis=0)
    # The horizontal axis: of the world axes made orthogonal to d, the one along which the body is longest.
    best, best_extent = np.zeros(3), -1.0
    for axis in np.eye(3):
        a = axis - (axis @ d) * d
        norm = np.linalg.norm(a)
        if norm < 1e-6:
            continue
        a = a / norm
        extent = float(np.ptp(rest @ a))
        if extent > best_extent + 1e-9:
            best, best_extent = a, extent
    return origin, best, -d


def cross_section(x: FloatArray, faces: IntArray, origin: FloatArray, normal: FloatArray) -> FloatArray:
    """Segments where the plane (origin, normal) cuts the triangles, (K, 2, 3), m."""
    dist = (x - origin) @ normal
    side = dist[faces] >= 0.0  # on-plane counts as positive, so each cut face has exactly two cut edges
    points = []
    for a, b in _EDGES:
        ia, ib = faces[:, a], faces[:, b]
        with np.errstate(invalid="ignore", divide="ignore"):
            t = dist[ia] / (dist[ia] - dist[ib])
            points.append(x[ia] + t[:, None] * (x[ib] - x[ia]))
    cut = np.stack([side[:, a] != side[:, b] for a, b in _EDGES], axis=1)  # (F, 3)
    faces_cut = np.flatnonzero(cut.sum(axis=1) == 2)
    pts = np.stack(points, axis=1)[faces_cut]  # (K, 3 edges, 3)
    which = cut[faces_cut]
    return pts[which].reshape(-1, 2, 3)


def _section_2d(x: FloatArray, setup: PressSetup) -> FloatArray:
    """The section of positions ``x`` (N, 3) in plane coordinates (u, w), (K, 2, 2), m."""
    origin, u, w = section_frame(setup)
    seg = cross_section(x, setup.model.faces, origin, np.cross(u, w))
    return np.stack([seg @ u, seg @ w], axis=-1)


def _near_plane(x: FloatArray, setup: PressSetup, index: IntArray) -> FloatArray:
    """In-plane coordinates of the vertices of ``index`` within half a mean edge of the section plane."""
    origin, u, w = section_frame(setup)
    rest = setup.model.rest_positions
    tol = 0.5 * float(np.mean(setup.model.rest_length))
    rel_rest = rest[index] - origin
    keep = np.abs(rel_rest @ np.cross(u, w)) <= tol
    near = x[index[keep]]
    return np.stack([near @ u, near @ w], axis=-1)


def _axis_name(vec: FloatArray) -> str:
    i = int(np.argmax(np.abs(vec)))
    return ("-" if vec[i] < 0 else "") + "xyz"[i]


def plot_snapshots(result: PressReleaseResult, path: Path) -> Path:
    """Cross-sections of both meshes at the snapshot times: the paper's figure 2 (a) and (b) side by side."""
    plt = _pyplot()
    from matplotlib.collections import LineCollection

    setup = result.setup
    variants = [v for v in VARIANTS if v in result.traces]
    times = result.traces[variants[0]].snapshot_t_s
    rest = setup.model.rest_positions.astype(np.float64)
    rest_2d = _section_2d(rest, setup)
    pinned = np.flatnonzero(setup.model.pinned)
    sections = {v: [_section_2d(x, setup) for x in result.traces[v].snapshots_m] for v in variants}
    everything = np.concatenate(
        [rest_2d.reshape(-1, 2)] + [s.reshape(-1, 2) for v in variants for s in sections[v]]
    )
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    size = float(np.max(hi - lo))
    pad, arrow = 0.08 * size, 0.25 * size
    n_cols = max(len(times), 1)
    # Size the panels to the data's aspect so that equal-aspect axes fill them.
    panel_h = 2.6
    panel_w = max(1.6, panel_h * (hi[0] - lo[0] + 2 * pad) / (hi[1] - lo[1] + 2 * pad + arrow))
    fig, axes = plt.subplots(
        len(variants),
        n_cols,
        figsize=(panel_w * n_cols + 0.9, panel_h * len(variants) + 0.8),
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    origin, u, w = section_frame(setup)
    for r, v in enumerate(variants):
        trace = result.traces[v]
        for c in range(n_cols):
            ax = axes[r][c]
            ax.add_collection(LineCollection(list(rest_2d), colors="0.7", linestyles="--", linewidths=0.8))
            if c < len(sections[v]):
                x = trace.snapshots_m[c]
                ax.add_collection(LineCollection(list(sections[v][c]), colors=COLORS[v], linewidths=1.6))
                pins = _near_plane(x, setup, pinned)
                ax.plot(pins[:, 0], pins[:, 1], "ks", ms=3, label="pinned")
                patch = _near_plane(x, setup, setup.patch)
                ax.plot(patch[:, 0], patch[:, 1], "o", color="tab:orange", ms=3, label="pressed")
                t = times[c]
                if 0.0 < t <= setup.release_s + 1e-9 and patch.size:
                    top = patch[np.argmax(patch[:, 1])]
                    ax.annotate(
                        "",
                        xy=(top[0], top[1]),
                        xytext=(top[0], top[1] + 0.8 * arrow),
                        arrowprops={"arrowstyle": "->", "color": "k", "lw": 1.5},
                    )
                se = float(np.interp(t, trace.t_s, trace.shape_error))
                ax.text(
                    0.03,
                    0.03,
                    f"shape error {100 * se:.3g} %",
                    transform=ax.transAxes,
                    fontsize=7,
                    va="bottom",
                )
            ax.set_xlim(lo[0] - pad, hi[0] + pad)
            ax.set_ylim(lo[1] - pad, hi[1] + pad + arrow)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
            if r == 0:
                ax.set_title(_snapshot_title(times[c], setup) if c < len(times) else "", fontsize=8)
            if c == 0:
                ax.set_ylabel(f"{LABELS[v]}\n{_axis_name(w)} (m)", fontsize=8)
            if r == len(variants) - 1:
                ax.set_xlabel(f"{_axis_name(u)} (m)", fontsize=8)
    axes[0][0].legend(fontsize=6, loc="upper left")
    normal = np.cross(u, w)
    normal = normal if normal[np.argmax(np.abs(normal))] > 0 else -normal  # name the plane "x = c", not "-x"
    offset = float(origin @ normal)
    offset = 0.0 if abs(offset) < 1e-9 else offset
    fig.suptitle(
        f"{setup.name}: section {_axis_name(normal)} = {offset:.3g} m through the pressed"
        f" patch; press {setup.force_n:g} N for {setup.release_s:g} s (grey dashed: rest shape)",
        fontsize=9,
    )
    fig.tight_layout()
    return _save(fig, path)


def _snapshot_title(t: float, setup: PressSetup) -> str:
    release = setup.release_s
    if t == 0.0:
        return "t = 0 s (rest)"
    if abs(t - release) < 1e-9:
        return f"t = {t:.2f} s (end of press)"
    if t > release:
        return f"t = {t:.2f} s (+{t - release:.2f} s)"
    return f"t = {t:.2f} s (pressed)"


def _shade_press(ax: Axes, setup: PressSetup) -> None:
    ax.axvspan(0.0, setup.release_s, color="0.92", zorder=0)


def plot_curves(result: PressReleaseResult, path: Path) -> Path:
    """Shape error, volume ratio, dent depth and energy against time for both models."""
    plt = _pyplot()
    setup = result.setup
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    panels = (
        (axes[0][0], "shape_error", "shape error (fraction of bounding radius)", True, 1.0),
        (axes[0][1], "volume_ratio", "enclosed volume / rest volume", False, 1.0),
        (axes[1][0], "dent_depth_m", "dent depth under the press (mm)", False, 1e3),
        (axes[1][1], "energy_j", "kinetic + elastic energy (J)", True, 1.0),
    )
    for ax, key, label, log, scale in panels:
        _shade_press(ax, setup)
        for v in VARIANTS:
            if v not in result.traces:
                continue
            tr = result.traces[v]
            y = np.asarray(getattr(tr, key)) * scale
            if log:
                y = np.where(y > 0, y, np.nan)
            ax.plot(tr.t_s, y, color=COLORS[v], label=LABELS[v], lw=1.4)
        if log:
            ax.set_yscale("log")
            # Decay to round-off (1e-16) says nothing more than decay to 1e-8 of the peak: cut it there.
            top = np.nanmax([np.nanmax(getattr(tr, key)) for tr in result.traces.values()]) * scale
            if np.isfinite(top) and top > 0:
                ax.set_ylim(bottom=top * 1e-8)
        ax.set_ylabel(label, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0][0].axhline(RECOVERY_THRESHOLD, color="k", ls=":", lw=1, label="1 % (recovered)")
    axes[0][1].axhline(0.0, color="k", ls=":", lw=1)
    axes[0][0].legend(fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("time (s); grey: force on", fontsize=9)
    fig.suptitle(
        f"{setup.name}: press {setup.force_n:g} N over {len(setup.patch)} vertices for {setup.release_s:g} s,"
        f" then release ({setup.integrator}, dt = {setup.dt_s * 1e3:g} ms)",
        fontsize=10,
    )
    fig.tight_layout()
    return _save(fig, path)


def plot_sweep(results: Sequence[SweepResult], path: Path) -> Path:
    """Residual shape error 4 s after release against press force, one panel per scene."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(results), figsize=(5.2 * len(results), 4.2), squeeze=False)
    floor = 1e-9
    for ax, res in zip(axes[0], results, strict=True):
        for v in VARIANTS:
            pts = res.points[v]
            f = np.array([p[0] for p in pts])
            e = np.array(
                [np.nan if s.residual_shape_error_4s is None else s.residual_shape_error_4s for _, s in pts]
            )
            ax.plot(f, np.maximum(e, floor), "o-", color=COLORS[v], label=LABELS[v], ms=4)
        c = res.critical
        if c.below_n is not None and c.above_n is not None:
            ax.axvspan(
                c.below_n, c.above_n, color="tab:red", alpha=0.25, label=f"critical ≈ {c.estimate_n:.3g} N"
            )
        if res.collapse_force_n is not None:
            ax.axvline(res.collapse_force_n, color="k", ls="--", lw=1, label="plain turns inside out")
        ax.axhline(RECOVERY_THRESHOLD, color="k", ls=":", lw=1, label="1 %")
        ax.text(
            0.98,
            0.02,
            f"values < {floor:g} (round-off) drawn at {floor:g}",
            transform=ax.transAxes,
            ha="right",
            va="bottom",
            fontsize=7,
        )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("press force (N)")
        ax.set_ylabel("shape error 4 s after release")
        ax.set_title(res.scene, fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def plot_integrators(study: IntegratorStudy, path: Path) -> Path:
    """Deviation from the reference against step, then shape error against time per step (x: divergence)."""
    plt = _pyplot()
    dts = sorted({row.dt_s for row in study.rows})
    names = list(dict.fromkeys(row.integrator for row in study.rows))
    n_cols = 3
    n_rows = math.ceil((len(dts) + 1) / n_cols)
    fig, grid = plt.subplots(n_rows, n_cols, figsize=(4.6 * n_cols, 3.5 * n_rows), squeeze=False)
    panels = [ax for row in grid for ax in row]
    cmap = plt.get_cmap("tab10")
    diverged_y = 1.0  # deviations are fractions of the radius; a divergence is drawn on top, at 100 %
    ax = panels[0]
    for name in names:
        rows = [r for r in study.rows if r.integrator == name]
        color = cmap(names.index(name))
        ok = [(r.dt_s * 1e3, r.deviation) for r in rows if r.deviation is not None]
        bad = [r.dt_s * 1e3 for r in rows if r.deviation is None]
        if ok:
            ax.plot(*zip(*ok, strict=True), "o-", color=color, label=name, ms=4)
        if bad:
            ax.plot(bad, [diverged_y] * len(bad), "x", color=color, ms=9, mew=2, label=None if ok else name)
    ax.set_xscale("log")
    ax.set_yscale("log")
    from matplotlib.ticker import NullLocator

    ax.xaxis.set_minor_locator(NullLocator())
    ax.set_xticks([dt * 1e3 for dt in dts], labels=[f"{dt * 1e3:g}" for dt in dts])
    ax.set_xlabel("dt (ms)")
    ax.set_ylabel("max RMS distance from reference / radius")
    ax.set_title("deviation from RK4 reference (x at top: diverged)", fontsize=8)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    ref = study.reference
    for ax, dt in zip(panels[1:], dts, strict=False):
        ax.plot(
            ref.t_s, ref.shape_error, "k--", lw=1, label=f"reference rk4 {study.reference_dt_s * 1e3:g} ms"
        )
        for row in study.rows:
            if row.dt_s != dt:
                continue
            color = cmap(names.index(row.integrator))
            tr = row.trace
            ax.plot(tr.t_s, tr.shape_error, color=color, lw=1.2, label=row.integrator)
            if tr.unstable_at_s is not None:
                ax.plot([tr.unstable_at_s], [0.5], "x", color=color, ms=9, mew=2)
        ax.set_yscale("log")
        ax.set_ylim(1e-8, 2.0)
        beyond = [r.integrator for r in study.rows if r.dt_s == dt and r.dt_s > r.stable_dt_s]
        note = f"\nbeyond stable-step estimate: {', '.join(beyond)}" if beyond else ""
        ax.set_title(f"dt = {dt * 1e3:g} ms{note}", fontsize=8)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("shape error")
        ax.grid(alpha=0.3)
    panels[1].legend(fontsize=7, loc="upper right")
    for ax in panels[len(dts) + 1 :]:
        ax.set_visible(False)
    fig.suptitle(f"{study.scene}, {study.variant} model: integrators at the paper's steps", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path

"""The scenarios' figures from recorded signals (matplotlib, no display needed).

Each function takes arrays and a file path and writes one PNG (or one video), so a scenario, a
notebook or a test can call it on any run's table.
"""

from __future__ import annotations

import contextlib
import fcntl
import shlex
import subprocess
from fractions import Fraction
from pathlib import Path

import numpy as np
from matplotlib import path as mpath
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter
from matplotlib.transforms import Bbox, IdentityTransform
from mpl_toolkits.mplot3d import proj3d

JOINTS = ("q1 (about Z)", "q2 (about Y)", "q3 (about X)")
SAVE_DPI = 110


def agg_figure(**kwargs) -> Figure:
    """A figure drawn by Agg into memory: no pyplot, so no global backend and no display."""
    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    # zlib's level 3: as small as its default 6 for these line drawings (±15 %), a third faster
    fig.savefig(tmp, dpi=SAVE_DPI, pil_kwargs={"compress_level": 3})
    tmp.replace(path)  # a figure is never seen half-written either
    return path


def pixel_samples(t, y, columns: int) -> np.ndarray:
    """Indices of the samples of a line over time ``t`` (ascending) that draw it as the whole
    series does at ``columns`` pixel columns across its span (or more): in each column the first,
    the last, the lowest and the highest sample (M4), so the line covers the same pixels. A 12 s
    trace at 1 kHz has 12000 samples for a figure some 900 pixels wide: matplotlib's cost (dashes,
    the legend's "best" place) goes with the samples, the picture with the pixels."""
    t, y = np.asarray(t), np.asarray(y)
    n = len(t)
    if n <= 4 * columns or not t[-1] > t[0]:
        return np.arange(n)
    column = np.minimum(((t - t[0]) * (columns / (t[-1] - t[0]))).astype(np.intp), columns - 1)
    first = np.flatnonzero(np.diff(column, prepend=-1))  # t ascending: each column's samples are a run
    last = np.append(first[1:], n) - 1
    by_value = np.lexsort((y, column))  # in each column's run: lowest first (NaN last)
    return np.unique(np.concatenate([first, last, by_value[first], by_value[last]]))


def over_time(fig, t, y):
    """(t, y) thinned by ``pixel_samples`` to the figure's pixel width, twice over: ready to plot
    (as given if their lengths differ, for matplotlib to say so)."""
    t, y = np.asarray(t), np.asarray(y)
    if len(t) != len(y):
        return t, y
    keep = pixel_samples(t, y, 2 * int(fig.get_figwidth() * SAVE_DPI))
    return t[keep], y[keep]


def joint_tracking(t, q_ref, q, path, title="Joint angles: supervisor's reference vs the arm"):
    """q_ref, q: (n, 3) arrays [rad]."""
    fig = agg_figure(figsize=(8, 7))
    axes = fig.subplots(3, 1, sharex=True)
    for k, ax in enumerate(axes):
        ax.plot(*over_time(fig, t, q_ref[:, k]), "k--", lw=1.2, label="reference")
        ax.plot(*over_time(fig, t, q[:, k]), lw=1.0, label="actual")
        ax.set_ylabel(f"{JOINTS[k]} [rad]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best")
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    return _save(fig, path)


def joint_errors(t, err, path, title="Joint angle errors q_ref - q"):
    fig = agg_figure(figsize=(8, 4))
    ax = fig.subplots()
    for k in range(err.shape[1]):
        ax.plot(*over_time(fig, t, err[:, k] * 1e6), lw=1.0, label=JOINTS[k])
    ax.set_ylabel("error [µrad]")
    ax.set_xlabel("time [s]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    return _save(fig, path)


def energy(t, e_kin, e_pot, e_total, path, title="Arm in free fall: kinetic, potential and total energy"):
    fig = agg_figure(figsize=(8, 6))
    ax, ax2 = fig.subplots(2, 1, sharex=True)
    ax.plot(*over_time(fig, t, e_kin), label="kinetic")
    ax.plot(*over_time(fig, t, e_pot), label="potential")
    ax.plot(*over_time(fig, t, e_total), "k", lw=1.5, label="total")
    ax.set_ylabel("energy [J]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    ax2.plot(*over_time(fig, t, (e_total - e_total[0]) / abs(e_total[0])), "k")
    ax2.set_ylabel("(E - E0) / |E0|")
    ax2.set_xlabel("time [s]")
    ax2.grid(True, alpha=0.3)
    return _save(fig, path)


def pendulum(t, q_ref, q, current, path, title="Drive in position mode: pendulum angle, error and current"):
    fig = agg_figure(figsize=(8, 7))
    axes = fig.subplots(3, 1, sharex=True)
    axes[0].plot(*over_time(fig, t, q_ref), "k--", lw=1.2, label="reference")
    axes[0].plot(*over_time(fig, t, q), lw=1.0, label="pendulum")
    axes[0].set_ylabel("angle [rad]")
    axes[0].legend(loc="best")
    axes[0].set_title(title)
    axes[1].plot(*over_time(fig, t, (q_ref - q) * 1e3))
    axes[1].set_ylabel("error [mrad]")
    axes[2].plot(*over_time(fig, t, current))
    axes[2].set_ylabel("motor current [A]")
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return _save(fig, path)


def step_responses(curves, path, title="Drive loops: step responses through the FMU"):
    """curves: [(label, t, reference, response, unit, predicted (t, y) or None)]."""
    fig = agg_figure(figsize=(8, 2.6 * len(curves)))
    axes = fig.subplots(len(curves), 1, squeeze=False)
    for ax, (label, t, ref, y, unit, pred) in zip(axes[:, 0], curves):
        ax.plot(t * 1e3, ref, "k--", lw=1.2, label="reference")
        ax.plot(t * 1e3, y, lw=1.5, label="FMU")
        if pred is not None:
            ax.plot(pred[0] * 1e3, pred[1], ":", color="tab:red", lw=1.5, label="python-control prediction")
        t0 = t[np.argmax(np.abs(ref - ref[0]) > 0)] if np.any(ref != ref[0]) else t[0]
        ax.set_xlim((t0 - 0.002) * 1e3, (t0 + (0.004 if label == "current" else 0.05)) * 1e3)
        ax.set_ylabel(f"{label} [{unit}]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("time [ms]")
    return _save(fig, path)


def letter_plane(points):
    """The letter's own plane from its planned points (n, 3): (centre, u, v), u along its width and
    v along its height, unit vectors. The plane is the best fit (principal axes); "up" is the
    world's z (or x, for a letter lying flat) projected into it; seen from the arm at the origin."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    normal = vt[2]
    up = np.array([0.0, 0.0, 1.0]) if abs(normal[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    v = up - np.dot(up, normal) * normal
    v /= np.linalg.norm(v)
    u = np.cross(v, normal)
    if np.dot(np.cross(u, v), centre) > 0:  # seen from the arm (at the origin): u x v towards it
        u = -u
    return centre, u, v


def drawn_path(t, p_ref, p, path, drawing=None, title="End point: drawn path over the planned path"):
    """p_ref, p: (n, 3) [m]. Three panels: the 3-D motion; the letter seen square-on in its own
    plane (the best-fit plane of the planned points while ``drawing``, a boolean mask, holds; "up"
    as in the world), with the deviation magnified so that micrometres show; the path error."""
    drawing = np.ones(len(t), bool) if drawing is None or not np.any(drawing) else np.asarray(drawing, bool)
    fig = agg_figure(figsize=(15, 4.8))
    fig.subplots_adjust(left=0.03, right=0.98, bottom=0.11, top=0.91, wspace=0.28)  # tight_layout's, measured once
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    ax.plot(*(p_ref.T * 1e3), "k--", lw=1.5, label="planned")
    ax.plot(*(p.T * 1e3), lw=1.0, label="drawn")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.set_title(title)
    ax.legend(loc="best")
    pts = p_ref[drawing]
    centre, u, v = letter_plane(pts)
    dev = p - p_ref
    err = np.linalg.norm(dev, axis=1)
    gain = 10 ** np.floor(np.log10(0.02 * np.ptp(pts @ u) / max(err[drawing].max(), 1e-15)))
    ax2 = fig.add_subplot(1, 3, 2)
    ax2.plot((p_ref[drawing] - centre) @ u * 1e3, (p_ref[drawing] - centre) @ v * 1e3, "k--", lw=1.5, label="planned")
    shown = p_ref[drawing] + gain * dev[drawing] - centre
    ax2.plot(shown @ u * 1e3, shown @ v * 1e3, lw=1.0, label=f"drawn, deviation x {gain:.0e}")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.set_xlabel("along the letter's width [mm]")
    ax2.set_ylabel("along its height [mm]")
    ax2.set_title("The letter in its plane")
    ax2.legend(loc="best", fontsize=8)
    ax2.grid(True, alpha=0.3)
    ax3 = fig.add_subplot(1, 3, 3)
    ax3.plot(*over_time(fig, t, err * 1e6))
    ax3.set_xlabel("time [s]")
    ax3.set_ylabel("|p - p_ref| [µm]")
    ax3.set_title("End-point path error")
    ax3.grid(True, alpha=0.3)
    return _save(fig, path)


def arm_points(q, L1, L2):
    """Base, joint 2, joint 3 of the arm for joint angles q (n, 3) (the seed's kinematics: link 2
    runs along its local Z after Rz(q1) Ry(q2)); the end point comes from the FMU itself."""
    n = len(q)
    c1, s1, c2, s2 = np.cos(q[:, 0]), np.sin(q[:, 0]), np.cos(q[:, 1]), np.sin(q[:, 1])
    base = np.zeros((n, 3))
    j2 = np.column_stack([np.zeros(n), np.zeros(n), np.full(n, L1)])
    j3 = j2 + L2 * np.column_stack([c1 * s2, s1 * s2, c2])
    return base, j2, j3


PEN_DOWN = 1  # the supervisor's `phase` while it draws (0 approach, 2 return, 3 done)
PHASE_NAMES = {0: "approach, pen up", 1: "drawing, pen down", 2: "return, pen up", 3: "done, pen up"}
INK = "#d62728"  # the drawn trace: no other artist in the letter's panel has this colour
VIDEO_SIZE = (1280, 720)  # pixels


def frame_indices(t, pen_down, fps=16.0, speed=2.0, idle_speed=8.0):
    """Sample indices of the video's frames, ``fps`` a second of video: the drawing plays at
    ``speed`` x real time and the pen-up motion (approach, return, the final hold) at
    ``idle_speed`` x, so that frames go where there is something to see. The last sample is a frame."""
    rate = np.where(np.asarray(pen_down[:-1], bool), 1.0 / speed, 1.0 / idle_speed)
    video_time = np.concatenate([[0.0], np.cumsum(rate * np.diff(t))])
    idx = np.searchsorted(video_time, np.arange(0.0, video_time[-1], 1.0 / fps))
    return np.unique(np.append(np.minimum(idx, len(t) - 1), len(t) - 1))


class _NumberField:
    """A right-aligned number of at most ``width`` characters, written by copying glyphs drawn
    once (monospace cells): laying out and rasterising a Text costs milliseconds a frame, copying a
    few hundred pixels microseconds. ``right`` and ``baseline`` are figure pixels; ``like``: a
    field of the same ``text`` style on the same baseline, whose glyphs this one copies too."""

    CHARS = "0123456789.-"

    def __init__(self, fig, right: float, baseline: float, width: int, like: _NumberField | None = None, **text):
        canvas = fig.canvas
        probe = fig.text(
            right,
            baseline,
            "0" * width,
            ha="right",
            va="baseline",
            animated=True,
            transform=IdentityTransform(),
            **text,
        )
        field = probe.get_window_extent(canvas.get_renderer())
        cell = field.width / width
        self.x0 = round(field.x0)
        box = Bbox([[self.x0, field.y0 - 2], [self.x0 + int(np.ceil(cell)) + 1, field.y1 + 2]])
        self.width = width
        self.shifts = [round(field.x0 + i * cell) - self.x0 for i in range(width)]
        self.box = Bbox([[self.x0, box.y0], [self.x0 + self.shifts[-1] + box.width, box.y1]])  # all its cells
        self.glyphs = like.glyphs if like is not None else self._glyphs(fig, probe, box)
        probe.remove()

    def _glyphs(self, fig, probe, box: Bbox) -> dict:
        """{character: its image in ``box``}, each drawn at the box's left edge."""
        canvas = fig.canvas
        clean = canvas.copy_from_bbox(box.padded(4))  # all that a glyph drawn at x0 can touch
        probe.set(ha="left", x=self.x0)
        glyphs = {}
        for char in self.CHARS:
            canvas.restore_region(clean)
            probe.set_text(char)
            fig.draw_artist(probe)
            glyphs[char] = canvas.copy_from_bbox(box)
        canvas.restore_region(clean)
        return glyphs

    def draw(self, renderer, text: str) -> None:
        """``text`` written into the Agg ``renderer`` (the canvas's: its own restore_region looks
        the renderer up for each glyph)."""
        for shift, char in zip(self.shifts, text.rjust(self.width)[-self.width :]):
            if char in self.glyphs:
                region = self.glyphs[char]
                _, y1, _, _ = region.get_extents()
                renderer.restore_region(region, None, (self.x0 + shift, y1))


class DrawingFrames:
    """The drawing video's figure (``VIDEO_SIZE``): on the left the arm in 3-D, looking over its
    shoulder at the letter; on the right the letter square-on in its own plane, filling the panel.
    Both show the planned path (dashed), the drawn trace (``INK``, pen down only) and the pen-up
    moves (dotted); the pen is a filled dot when down, a ring when up; the time, the phase and the
    path error are written above. Everything that never moves is drawn once. The view never
    changes either, so the arm and the trace are projected to pixels once, and each frame draws
    plain 2-D lines (mplot3d re-projects a 3-D line each time it is drawn). The trace, which only
    grows, is drawn into a saved image piece by piece as the frames reach it: ``render(k)`` puts
    back from that image the boxes that moved in the frame before, adds the samples since then and
    draws what moves; ``changed`` lists the boxes of pixels that may differ from the frame before."""

    def __init__(self, t, q, p, p_ref, L1, L2, phase=None):
        self.t = np.asarray(t)
        self.phase = np.full(len(t), PEN_DOWN) if phase is None else np.rint(phase).astype(int)
        self.pen_down = self.phase == PEN_DOWN
        self.err = np.linalg.norm(p - p_ref, axis=1)
        arm = np.stack(arm_points(q, L1, L2) + (p,), axis=1)  # (n, 4 points, xyz)
        down = self.pen_down[:, None]
        letter = p_ref[self.pen_down] if self.pen_down.any() else p_ref
        centre, u, v = letter_plane(letter)

        def in_plane(x):  # [mm] along the letter's width and height
            return np.column_stack([(x - centre) @ u, (x - centre) @ v]) * 1e3

        # the runs of samples with the pen down (ink) or up: [start, end) each
        self.run_starts = np.flatnonzero(np.diff(self.pen_down, prepend=not self.pen_down[:1].any()))
        self.run_ends = np.append(self.run_starts[1:], len(t))
        self.fig = agg_figure(figsize=(VIDEO_SIZE[0] / 100, VIDEO_SIZE[1] / 100), dpi=100)
        # the planned strokes, one NaN between them: the same line as a NaN for each pen-up
        # sample, and one that starts with a number (mplot3d masks what is not, and matplotlib's
        # unit check steps through masked samples one by one in Python until it finds one)
        stroke_end = ~self.pen_down & np.concatenate([[False], self.pen_down[:-1]])
        planned = np.where(down, p_ref, np.nan)[self.pen_down | stroke_end]
        self.arm_axes = self._arm_panel(arm, planned, np.cross(u, v))
        self.letter_axes = self._letter_panel(in_plane(planned), in_plane(letter))
        self._header()
        self.fig.legend(
            handles=[self.planned_line, self.ink_line.line, self.up_line.line, self.arm_line.line],
            labels=["planned", "drawn (pen down)", "pen up", "arm"],
            loc="lower left",
            bbox_to_anchor=(0.02, 0.01),
            ncol=4,
            frameon=False,
        )
        self.fig.canvas.draw()
        # pixels (display coordinates) of the arm's points and of the pen in either panel
        self.arm = self._projected(arm.reshape(-1, 3)).reshape(len(arm), 4, 2)
        self.pen3 = self._projected(np.asarray(p))
        self.pen2 = self.letter_axes.transData.transform(in_plane(p))
        w, h = VIDEO_SIZE
        number = dict(fontsize=13, family="monospace")
        self.time_field = _NumberField(self.fig, 0.14 * w, 0.905 * h, 6, **number)
        self.err_field = _NumberField(self.fig, 0.76 * w, 0.905 * h, 7, like=self.time_field, **number)
        self.phase_names, phase_box = self._phase_names()
        # the canvas's pixels, top row first, and the image of the trace so far beside them
        self.pixels = np.asarray(self.fig.canvas.buffer_rgba())
        self.background = self.pixels.copy()
        self.trace = self.background.copy()
        self.traced = 0  # samples [0, traced) of the trace are in `trace`
        # what is written over the header every frame, its old text cleared first
        self.header = np.array([_rows_and_columns(box) for box in (phase_box, self.time_field.box, self.err_field.box)])
        self.moved = _WHOLE_FRAME  # boxes drawn over since `trace`: put back before the next frame
        self.changed = _WHOLE_FRAME

    def _projected(self, xyz) -> np.ndarray:
        """Pixels (display coordinates, n x 2) of points (n, 3) [m] in the arm's panel as drawn."""
        ax = self.arm_axes
        x, y, _ = proj3d.proj_transform(*np.asarray(xyz, float).T, ax.get_proj())
        return ax.transData.transform(np.column_stack([x, y]))

    def _header(self):
        """The title and the clock line but its numbers (``_NumberField``) and phase (``_phase_names``)."""
        text = dict(fontsize=13, family="monospace")
        self.fig.text(
            0.5,
            0.955,
            "MRobot draws the letter: the arm (left), the letter square-on in its plane, seen from the arm (right)",
            ha="center",
            fontsize=14,
        )
        self.fig.text(0.08, 0.905, "t =", ha="right", **text)
        self.fig.text(0.145, 0.905, "s", **text)
        self.fig.text(0.70, 0.905, "path error", ha="right", **text)
        self.fig.text(0.765, 0.905, "µm", **text)
        self.phase_text = self.fig.text(0.42, 0.905, "", ha="center", animated=True, **text)

    def _phase_names(self) -> tuple[dict, Bbox]:
        """Each phase's name written into the static image, {phase: the saved box around it}, and
        that box (the same for all)."""
        canvas, renderer = self.fig.canvas, self.fig.canvas.get_renderer()
        names = {phase: PHASE_NAMES.get(int(phase), f"phase {phase}") for phase in np.unique(self.phase)}
        boxes = []
        for name in names.values():
            self.phase_text.set_text(name)
            boxes.append(self.phase_text.get_window_extent(renderer).padded(3))
        box = Bbox.union(boxes)
        background = canvas.copy_from_bbox(box)
        out = {}
        for phase, name in names.items():
            canvas.restore_region(background)
            self.phase_text.set_text(name)
            self.fig.draw_artist(self.phase_text)
            out[phase] = canvas.copy_from_bbox(box)
        canvas.restore_region(background)
        return out, box

    def _arm_panel(self, arm, planned, towards_arm):
        ax = self.fig.add_axes((0.0, 0.08, 0.44, 0.8), projection="3d")
        (self.planned_line,) = ax.plot(*planned.T, "--", color="0.2", lw=1.0)
        lo = np.nanmin(arm.reshape(-1, 3), axis=0) - 0.02
        hi = np.nanmax(arm.reshape(-1, 3), axis=0) + 0.02
        ax.set(
            xlim=(lo[0], hi[0]),
            ylim=(lo[1], hi[1]),
            zlim=(max(lo[2], 0.0), hi[2]),
            xlabel="x [m]",
            ylabel="y [m]",
            zlabel="z [m]",
        )
        ax.set_box_aspect(hi - np.array([0.0, 0.0, max(lo[2], 0.0)]) - np.array([lo[0], lo[1], 0.0]))
        # over the arm's shoulder: 35 deg beside the letter's normal, from the arm's side
        ax.view_init(elev=20, azim=np.degrees(np.arctan2(towards_arm[1], towards_arm[0])) + 35)
        ax.tick_params(labelsize=8)
        self.arm_line = _PixelLine(self.fig, ax, marker="o", lw=3, ms=5, color="tab:blue")
        # round caps: the trace drawn in pieces joins as one line's round joins would
        self.ink3_line = _PixelLine(self.fig, ax, lw=2, color=INK, solid_capstyle="round")
        self.up3_line = _PixelLine(self.fig, ax, ls=":", lw=1.2, color="0.45")
        return ax

    def _letter_panel(self, planned, letter):
        ax = self.fig.add_axes((0.5, 0.09, 0.48, 0.79))
        ax.plot(*planned.T, "--", color="0.2", lw=1.0)
        lo, hi = letter.min(axis=0), letter.max(axis=0)
        margin = 0.06 * max(np.max(hi - lo), 1e-3)
        ax.set(
            xlim=(lo[0] - margin, hi[0] + margin),
            ylim=(lo[1] - margin, hi[1] + margin),
            xlabel="along the letter's width [mm]",
            ylabel="along its height [mm]",
        )
        ax.set_aspect("equal", adjustable="box")
        ax.grid(True, alpha=0.3)
        self.ink_line = _PixelLine(self.fig, ax, lw=2.5, color=INK, solid_capstyle="round")
        self.up_line = _PixelLine(self.fig, ax, ls=":", lw=1.2, color="0.45")
        dot = dict(ls="none", marker="o", ms=10, mew=2)
        self.pen_dot = {  # a dot when down, a ring when up
            True: _PixelLine(self.fig, ax, color=INK, **dot),
            False: _PixelLine(self.fig, ax, markerfacecolor="none", markeredgecolor="0.3", **dot),
        }
        return ax

    def _draw(self, line: _PixelLine, xy, points_per_box=16) -> np.ndarray:
        """``line`` through pixels ``xy`` (n, 2) drawn on the canvas; the boxes it may have drawn
        in (``_boxes_along``)."""
        line.draw(self.fig.canvas.get_renderer(), xy)
        return _boxes_along(xy, line.pad, points_per_box)

    def _draw_trace(self, first: int, end: int) -> list[np.ndarray]:
        """Samples [first, end) of the trace, each run (pen down: ink; up: dotted) with its lines;
        the boxes drawn in."""
        boxes = []
        for start, stop in zip(self.run_starts, self.run_ends):
            if stop <= first or start >= end:
                continue
            piece = slice(max(start, first), min(stop, end))
            lines = (self.ink3_line, self.ink_line) if self.pen_down[start] else (self.up3_line, self.up_line)
            boxes += [self._draw(lines[0], self.pen3[piece]), self._draw(lines[1], self.pen2[piece])]
        return boxes

    def _trace_until(self, end: int) -> list[np.ndarray]:
        """The canvas holding the trace of samples [0, end), as ``trace`` does after it (from the
        bare background for an earlier frame); the boxes that changed in it."""
        boxes = [self.moved]
        _copy_boxes(self.trace, self.pixels, self.moved)
        if end < self.traced:
            self.pixels[:], self.trace[:], self.traced = self.background, self.background, 0
            boxes.append(_WHOLE_FRAME)
        if end > self.traced:
            drawn = self._draw_trace(max(self.traced - 1, 0), end)  # from the last sample drawn: the pieces join
            _copy_boxes(self.pixels, self.trace, np.concatenate(drawn))
            self.traced = end
            boxes += drawn
        return boxes

    def render(self, k: int):
        """Frame ``k`` (a sample index): the canvas's RGBA buffer, (height, width, 4) bytes."""
        down = bool(self.pen_down[k])
        run_start = int(self.run_starts[np.searchsorted(self.run_starts, k, side="right") - 1])
        # a dotted run is saved only once it is complete: drawn in one piece, its dots stay even
        changed = self._trace_until(k + 1 if down else run_start)
        moved = [] if down else self._draw_trace(run_start, k + 1)
        canvas = self.fig.canvas
        canvas.restore_region(self.phase_names[self.phase[k]])
        moved += [
            self._draw(self.arm_line, self.arm[k], points_per_box=1),
            self._draw(self.pen_dot[down], self.pen2[k : k + 1]),
            self.header,
        ]
        renderer = canvas.get_renderer()
        self.time_field.draw(renderer, f"{self.t[k]:.2f}")
        self.err_field.draw(renderer, f"{self.err[k] * 1e6:.2f}")
        self.moved = np.concatenate(moved)
        self.changed = np.concatenate(changed + [self.moved])
        return canvas.buffer_rgba()


class _PixelLine:
    """A line of one style drawn at given pixels (display coordinates) over ``ax``, clipped to it
    as the axes' own lines are. Its Line2D (``line``) draws once into a renderer that keeps what
    it is handed instead of drawing, its graphics contexts and markers; each frame hands Agg those
    with a path through its pixels: Line2D's own work for a draw (units, a new path and its
    transform, fresh graphics contexts) costs more than Agg drawing it. ``pad``: how far its ink
    reaches beyond its points [px], antialiasing included."""

    def __init__(self, fig, ax, **style):
        self.line = Line2D([0.0, 1.0], [0.0, 1.0], transform=IdentityTransform(), **style)
        self.line.set_figure(fig)
        self.line.set_clip_box(ax.bbox)  # a live box: where the axes end up once laid out
        recorder = _DrawRecorder(fig.canvas.get_renderer())
        self.line.draw(recorder)
        self.calls = recorder.calls
        line = self.line
        marker = line.get_markersize() + line.get_markeredgewidth() if line.get_marker() != "None" else 0.0
        self.pad = max(line.get_linewidth(), marker) / 2 * fig.dpi / 72 + 2

    def draw(self, renderer, xy) -> None:
        path = mpath.Path(xy)
        for gc, marker in self.calls:
            if marker is None:
                renderer.draw_path(gc, path, _PIXELS)
            else:
                marker_path, marker_transform, face = marker
                renderer.draw_markers(gc, marker_path, marker_transform, path, _PIXELS, face)


class _DrawRecorder:
    """A renderer that keeps the graphics context (and the marker) of each path it is asked to
    draw, draws nothing, and passes everything else to ``renderer``."""

    def __init__(self, renderer):
        self.renderer, self.calls = renderer, []

    def __getattr__(self, name):
        return getattr(self.renderer, name)

    def draw_path(self, gc, path, transform, rgbFace=None) -> None:
        if rgbFace is not None:
            raise ValueError("a line's filled path: only strokes and markers are replayed")
        self.calls.append((gc, None))

    def draw_markers(self, gc, marker_path, marker_trans, path, trans, rgbFace=None) -> None:
        self.calls.append((gc, (marker_path, marker_trans, rgbFace)))


_PIXELS = IdentityTransform()
# A box of pixels: [first row, end row, first column, end column), rows from the top of the image.
_WHOLE_FRAME = np.array([[0, VIDEO_SIZE[1], 0, VIDEO_SIZE[0]]])


def _rows_and_columns(box: Bbox) -> np.ndarray:
    """A box in display coordinates (y up) as pixels of the image, [row0, row1, col0, col1)."""
    height = VIDEO_SIZE[1]
    return np.array([height - np.ceil(box.y1), height - np.floor(box.y0), np.floor(box.x0), np.ceil(box.x1)], int)


def _boxes_along(xy, pad: float, points_per_box: int) -> np.ndarray:
    """Boxes of pixels (m, 4: [row0, row1, col0, col1), clipped to the image) that together hold
    a line through display points ``xy`` (n, 2) and ``pad`` pixels around it: one a run of
    ``points_per_box`` segments (one box a segment for a few long ones: a box around a slanted
    line holds mostly what it does not touch; many boxes cost more than they save). Points that
    are not numbers are not drawn, nor boxed (fmin and fmax pass over them)."""
    starts = np.arange(0, max(len(xy) - 1, 1), points_per_box)
    ends = np.minimum(starts + points_per_box, len(xy) - 1)
    lo = np.fmin(np.fmin.reduceat(xy, starts), xy[ends])
    hi = np.fmax(np.fmax.reduceat(xy, starts), xy[ends])
    width, height = VIDEO_SIZE
    # display y runs up, rows down; whole pixels outward (floor + 1 for the far edges)
    edges = np.floor(np.column_stack([hi[:, 1] + pad, lo[:, 1] - pad, lo[:, 0] - pad, hi[:, 0] + pad]))
    boxes = edges * [-1.0, -1.0, 1.0, 1.0] + [height - 1.0, height, 0.0, 1.0]
    return np.fmax(np.fmin(boxes, [height, height, width, width]), 0.0).astype(int)  # no number: empty


def _copy_boxes(source: np.ndarray, target: np.ndarray, boxes: np.ndarray) -> None:
    for r0, r1, c0, c1 in boxes.tolist():
        target[r0:r1, c0:c1] = source[r0:r1, c0:c1]


class Yuv420:
    """RGBA frames (height, width, 4) as yuv420p, the encoder's own input, in one buffer (the Y,
    U and V planes, BT.601 limited range as ffmpeg converts by default). Only the 8 x 8 tiles that
    a frame may have changed (the boxes its drawing says) are converted: a drawing video changes
    in a few per cent of them a frame, and converting whole frames (ffmpeg's swscale, fed RGBA)
    doubles the encoder's time; a third of the bytes go through the pipe."""

    TILE = 8
    BAND = 48  # rows of pixels converted at a time when the whole frame is (an even number)
    Y = np.array([0.256788, 0.504129, 0.097906])  # per unit of R, G, B in 0..255
    U = np.array([-0.148223, -0.290993, 0.439216])
    V = np.array([0.439216, -0.367788, -0.071427])

    def __init__(self, width: int, height: int):
        if width % self.TILE or height % self.TILE:
            raise ValueError(f"a {width} x {height} video: width and height must be multiples of {self.TILE}")
        rows, cols, n = height // self.TILE, width // self.TILE, width * height
        self.buffer = np.empty(n * 3 // 2, np.uint8)
        self.y = self.buffer[:n].reshape(rows, self.TILE, cols, self.TILE)
        half = self.TILE // 2
        self.u = self.buffer[n : n + n // 4].reshape(rows, half, cols, half)
        self.v = self.buffer[n + n // 4 :].reshape(rows, half, cols, half)
        self.tiles = (rows, cols)
        self.whole = np.array([[0, height, 0, width]])
        self.previous: np.ndarray | None = None  # the frame before, as it was converted

    def __call__(self, rgba, changed=None) -> np.ndarray:
        """The frame's yuv420p bytes (this object's buffer: valid until the next call); ``rgba``:
        any buffer of its bytes (the canvas's ``buffer_rgba()``); ``changed``: the boxes of pixels
        that may differ from the frame converted before, (m, 4) [row0, row1, col0, col1) (all of
        it if not given)."""
        (rows, cols), tile = self.tiles, self.TILE
        raw = np.frombuffer(rgba, np.uint8)
        # compared two pixels at a time (uint64: half the elements)
        pairs = raw.view(np.uint64).reshape(rows, tile, cols, tile // 2)
        if self.previous is None:
            ti, tj = np.nonzero(np.ones(self.tiles, bool))
            self.previous = pairs.copy()
        else:
            ti, tj = np.nonzero(self._tiles(self.whole if changed is None else changed))
            # a box drawn in holds many tiles the frame left as they were: those are not converted
            now = pairs[ti, :, tj, :]
            differ = np.flatnonzero((now != self.previous[ti, :, tj, :]).any(axis=(1, 2)))
            ti, tj = ti[differ], tj[differ]
            self.previous[ti, :, tj, :] = now[differ]
        if ti.size == rows * cols:  # the same arithmetic, on whole rows: no copying into tiles
            self._convert_rows(raw.reshape(rows * tile, cols * tile, 4))
        elif ti.size:
            y, u, v = self._converted(raw.reshape(rows, tile, cols, tile, 4)[ti, :, tj, :, :])
            self.y[ti, :, tj, :], self.u[ti, :, tj, :], self.v[ti, :, tj, :] = y, u, v
        return self.buffer

    def _convert_rows(self, rgba) -> None:
        """A whole frame (height, width, 4), a band of ``BAND`` rows at a time: the arrays the
        arithmetic goes through stay small, in the cache and reused (a whole frame's are fresh
        pages, 11 MB of int32, and cost more than the arithmetic)."""
        (rows, cols), tile = self.tiles, self.TILE
        y = self.y.reshape(rows * tile, cols * tile)
        u, v = (plane.reshape(rows * tile // 2, cols * tile // 2) for plane in (self.u, self.v))
        for top in range(0, rows * tile, self.BAND):
            band, half = slice(top, top + self.BAND), slice(top // 2, (top + self.BAND) // 2)
            y[band], u[half], v[half] = self._converted(rgba[band])

    def _converted(self, rgba) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The Y, U, V of pixels (..., rows, columns, 4), the chroma of each 2 x 2 pixels' mean,
        as uint8: in integers, the coefficients in 16 fraction bits (float32 arithmetic costs
        five times as much), element by element, so a pixel's value does not depend on the shape."""
        r, g, b = (rgba[..., channel].astype(np.int32) for channel in range(3))
        y = self._weighed((r, g, b), self.Y, 16)
        r, g, b = (c[..., 0::2, 0::2] + c[..., 0::2, 1::2] + c[..., 1::2, 0::2] + c[..., 1::2, 1::2] for c in (r, g, b))
        return y, self._weighed((r, g, b), self.U, 128, 2), self._weighed((r, g, b), self.V, 128, 2)

    @staticmethod
    def _weighed(rgb, weights, offset: int, sum_bits: int = 0) -> np.ndarray:
        """offset + weights . rgb, rounded to uint8; ``rgb``: int32 channels, sums of 2**sum_bits
        pixels each."""
        shift = 16 + sum_bits
        total = np.full(rgb[0].shape, (offset << shift) + (1 << (shift - 1)), np.int32)
        for channel, weight in zip(rgb, np.rint(weights * 65536).astype(np.int32)):
            total += channel * weight
        total >>= shift
        return total.astype(np.uint8)

    def _tiles(self, boxes) -> np.ndarray:
        """The tiles (rows, cols of them) that the boxes of pixels touch, as a mask: +1 and -1 at
        each box's corners, summed down and across (a loop over the boxes costs more)."""
        (rows, cols), tile = self.tiles, self.TILE
        boxes = np.asarray(boxes).reshape(-1, 4)
        boxes = boxes[(boxes[:, 0] < boxes[:, 1]) & (boxes[:, 2] < boxes[:, 3])]
        r0, c0 = boxes[:, 0] // tile, boxes[:, 2] // tile
        r1, c1 = -(-boxes[:, 1] // tile), -(-boxes[:, 3] // tile)
        at = np.concatenate([r0 * (cols + 1) + c0, r0 * (cols + 1) + c1, r1 * (cols + 1) + c0, r1 * (cols + 1) + c1])
        signs = np.repeat([1.0, -1.0, -1.0, 1.0], len(boxes))
        corners = np.bincount(at, signs, (rows + 1) * (cols + 1)).reshape(rows + 1, cols + 1)
        return corners.cumsum(axis=0).cumsum(axis=1)[:rows, :cols] > 0.5


class _VideoFile:
    """An H.264 MP4 through imageio-ffmpeg's ffmpeg (a GIF if that is not available) of RGBA
    frames added one at a time, written atomically when the block ends (removed if it raised);
    ``path``: the file it writes. ffmpeg starts on entering, so it gets ready while the caller draws."""

    PIPE_BYTES = 1 << 20  # Linux's most for an unprivileged process: ffmpeg reads while we draw

    def __init__(self, path, fps: float):
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            import imageio_ffmpeg
        except ImportError:
            imageio_ffmpeg = None
        self.path = path.with_suffix(".mp4" if imageio_ffmpeg else ".gif")
        self.tmp = self.path.with_name(f".{self.path.stem}.tmp{self.path.suffix}")
        self.ffmpeg = self.gif = None
        if imageio_ffmpeg:
            self.ffmpeg = _start_encoder(imageio_ffmpeg.get_ffmpeg_exe(), self.tmp, fps)
            with contextlib.suppress(OSError):  # a smaller pipe only costs waiting
                fcntl.fcntl(self.ffmpeg.stdin, getattr(fcntl, "F_SETPIPE_SZ", 1031), self.PIPE_BYTES)
            self.planes = Yuv420(*VIDEO_SIZE)
        else:
            import imageio.v2 as imageio

            self.gif = imageio.get_writer(self.tmp, duration=1.0 / fps)

    def add(self, rgba, changed=None) -> None:
        """A frame; ``changed``: as ``Yuv420`` takes it."""
        if self.ffmpeg is not None:
            try:
                self.ffmpeg.stdin.write(self.planes(rgba, changed))
            except BrokenPipeError:
                raise self._failure(self.ffmpeg.wait()) from None
        else:
            self.gif.append_data(np.asarray(rgba)[:, :, :3])

    def __enter__(self) -> _VideoFile:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if self.ffmpeg is not None:
                self._finish(stop=exc_type is not None)
            else:
                self.gif.close()
        except BaseException:
            self.tmp.unlink(missing_ok=True)
            raise
        if exc_type is None:
            self.tmp.replace(self.path)
        else:
            self.tmp.unlink(missing_ok=True)

    def _finish(self, stop: bool) -> None:
        """ffmpeg finishes the file once its input ends (or is stopped, after an error)."""
        if stop:
            self.ffmpeg.kill()
        with contextlib.suppress(BrokenPipeError):
            self.ffmpeg.stdin.close()
        status = self.ffmpeg.wait()
        if status and not stop:
            raise self._failure(status)

    def _failure(self, status: int) -> RuntimeError:
        return RuntimeError(f"ffmpeg failed (exit status {status}) writing {self.tmp}: {shlex.join(self.ffmpeg.args)}")


def _start_encoder(ffmpeg: str, path: Path, fps: float) -> subprocess.Popen:
    """ffmpeg reading yuv420p frames of ``VIDEO_SIZE`` on its stdin into an H.264 MP4 ``path``.
    A white page with a few lines: x264's fastest preset costs little on disk; a constant
    quantizer (no rate control's look at each frame first) a fifth less CPU than a constant rate
    factor and a third less on disk, at 52 dB PSNR; one thread, as the frames come slower than it
    encodes them, and its threads cost CPU the figures need. Its own process group, as
    imageio-ffmpeg starts it: a Ctrl-C reaches us, who stop it, not it half-way through a frame
    (without imageio-ffmpeg's ``preexec_fn``, which makes Python fork this process whole)."""
    width, height = VIDEO_SIZE
    rate = Fraction(fps).limit_denominator()
    cmd = [ffmpeg, "-nostdin", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "yuv420p"]
    cmd += ["-s", f"{width}x{height}", "-r", str(rate), "-i", "pipe:0"]
    cmd += ["-c:v", "libx264", "-preset", "ultrafast", "-qp", "20", "-threads", "1", "-pix_fmt", "yuv420p"]
    return subprocess.Popen([*cmd, str(path)], stdin=subprocess.PIPE, process_group=0)


def write_video(frames: DrawingFrames, indices, path, fps=16.0) -> Path:
    """Frames ``indices`` of ``frames`` as an H.264 MP4 by imageio-ffmpeg's ffmpeg (a GIF if that is
    not available), written atomically; returns the path written."""
    with _VideoFile(path, fps) as video:
        for k in indices:
            video.add(frames.render(k), frames.changed)
    return video.path


def animation(t, q, p, p_ref, L1, L2, path, phase=None, fps=16.0, speed=2.0, idle_speed=8.0):
    """The video of the arm drawing (see ``DrawingFrames`` and ``frame_indices``); ``phase`` is the
    supervisor's phase per sample (pen down while it is ``PEN_DOWN``). Returns the path written."""
    with _VideoFile(path, fps) as video:  # ffmpeg starts while the figure is drawn
        frames = DrawingFrames(t, q, p, p_ref, L1, L2, phase)
        for k in frame_indices(t, frames.pen_down, fps, speed, idle_speed):
            video.add(frames.render(k), frames.changed)
    return video.path


# ------------------------------------------------------------------------------- coupling estimate
# The figure of a run's coupling estimate (cosim/engine/coupling.py), results/<scenario>/coupling_error.png.
# Left: per Real connection, the RMS and the maximum of its coupling defect (zero for a connection
# whose source had published for the target's step before the target took it: nothing was
# extrapolated). Right: the energy residual of each power bond along the run.
def coupling_error(coupling: dict, trace: tuple[np.ndarray, np.ndarray], bond_names: list[str], path: Path) -> Path:
    """``coupling``: the summary's "coupling" section; ``trace``: History.residual_trace()."""
    fig = agg_figure(figsize=(12, 4.8))
    ax, ax_e = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    names = [n for n, c in coupling["connections"].items() if c["steps"]]
    rms = np.array([coupling["connections"][n]["defect_rms"] for n in names])
    worst = np.array([coupling["connections"][n]["defect_max"] for n in names])
    y = np.arange(len(names))
    floor = np.min(rms[rms > 0]) / 10 if np.any(rms > 0) else 1e-12  # the axis's left end
    exact = worst == 0  # nothing extrapolated: a log axis has no bar for it, so it says so
    ax.barh(y[~exact] + 0.2, worst[~exact], height=0.4, label="max", color="tab:red")
    ax.barh(y[~exact] - 0.2, rms[~exact], height=0.4, label="RMS", color="tab:blue")
    for row in y[exact]:
        ax.text(
            floor * 1.3,
            row,
            "0: published before the step",
            va="center",
            fontsize=7,
            color="0.3",
            backgroundcolor="white",
        )
    ax.set_xscale("log")
    ax.set_xlim(left=floor)
    ax.xaxis.set_major_formatter(FuncFormatter(_decade))
    ax.set_yticks(y)
    ax.set_yticklabels(names, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("coupling defect per step (the signal's unit)")
    ax.set_title("extrapolated (or held) value vs the source at the step's end")
    ax.legend(fontsize=8)
    ax.grid(True, axis="x", which="both", alpha=0.3)
    t, residual = trace
    for k, name in enumerate(bond_names):
        ax_e.plot(t, residual[:, k], label=name)
    ax_e.set_xlabel("time [s]")
    ax_e.set_ylabel("energy residual [J]")
    ax_e.set_title("power bonds: energy delivered minus received")
    if bond_names:
        ax_e.legend(fontsize=7)
    ax_e.grid(True, alpha=0.3)
    _leave_room_for_names(fig, ax)
    return _save(fig, path)


SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _decade(x: float, pos=None) -> str:
    """A log axis's label at a power of ten, "10⁻⁵", in plain text with superscript digits: as the
    default (mathtext) labels look, without parsing TeX for each label (some 15 % of this figure)."""
    exponent = round(np.log10(x))
    return f"10{str(exponent).translate(SUPERSCRIPT)}" if np.isclose(x, 10.0**exponent) else ""


def _leave_room_for_names(fig, ax) -> None:
    """tight_layout's margins without its cost (it draws the whole figure once more): the left
    margin as wide as the longest connection name, the rest fixed for this figure's size."""
    fig.set_dpi(SAVE_DPI)  # text is laid out at whole pixel sizes: measured as it will be drawn
    renderer = fig.canvas.get_renderer()
    names = max((label.get_window_extent(renderer).width for label in ax.get_yticklabels()), default=0.0)
    left = (names + 12.0) / fig.bbox.width
    fig.subplots_adjust(left=left, right=0.985, bottom=0.11, top=0.93, wspace=_gap(left, 0.985, 130.0 / fig.bbox.width))


def _gap(left: float, right: float, gap: float) -> float:
    """subplots_adjust's wspace (a fraction of an axes' width) for two axes ``gap`` apart."""
    return gap / ((right - left - gap) / 2)

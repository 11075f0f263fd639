"""The drawing video's frames: the arm and the letter drawn once, then each frame by copying and
drawing only what moved (``DrawingFrames``), and which samples become frames (``frame_indices``).
video_encode.py turns them into the video file.
"""

from __future__ import annotations

import numpy as np
from matplotlib import path as mpath
from matplotlib.lines import Line2D
from matplotlib.transforms import Bbox, IdentityTransform
from mpl_toolkits.mplot3d import proj3d

from .figures import agg_figure, arm_points, letter_plane, unhinted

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

    @unhinted  # every text of the video is drawn here, once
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

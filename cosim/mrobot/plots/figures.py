"""The scenarios' figures from recorded signals (matplotlib, no display needed).

Each function takes arrays and a file path and writes one PNG, so a scenario, a notebook or a test
can call it on any run's table. The drawing video is video_frames.py (its frames) and
video_encode.py (their encoding).
"""

from __future__ import annotations

import functools
import struct
import zlib
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, NullFormatter

JOINTS = ("q1 (about Z)", "q2 (about Y)", "q3 (about X)")
SAVE_DPI = 110


# The figures' text is drawn unhinted: FreeType runs a glyph's hinting program (the font's
# bytecode) each time it loads the glyph, and matplotlib loads each character of a text three
# times (measured, laid out, drawn). Unhinted, a text costs a quarter less, a tenth of the CPU of
# draw_m's figures and video; the letters look the same, their stems not snapped to whole pixels.
UNHINTED = {"text.hinting": "no_hinting"}


def unhinted(draw):
    """``draw`` (a figure function) with its text unhinted (``UNHINTED``), from the figure's
    first text measured to its last drawn: matplotlib keeps a text's size, once measured, for the
    figure's lifetime, whatever the hinting it is drawn with."""

    @functools.wraps(draw)
    def with_unhinted_text(*args, **kwargs):
        with matplotlib.rc_context(UNHINTED):
            return draw(*args, **kwargs)

    return with_unhinted_text


def agg_figure(**kwargs) -> Figure:
    """A figure drawn by Agg into memory: no pyplot, so no global backend and no display."""
    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    """``fig`` drawn at ``SAVE_DPI`` into the PNG ``path`` (written atomically), as savefig would."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    fig.set_dpi(SAVE_DPI)  # what savefig(dpi=...) does for the draw
    fig.canvas.draw()
    tmp.write_bytes(png_bytes(np.asarray(fig.canvas.buffer_rgba()), SAVE_DPI))
    tmp.replace(path)  # a figure is never seen half-written either
    return path


def png_bytes(rgba: np.ndarray, dpi: float) -> bytes:
    """An RGBA image (rows, columns, 4) of uint8 as a PNG file's bytes, with the chunks savefig
    writes (its resolution, matplotlib as its software). Every row is filtered "Up" (its bytes
    minus the row's above, modulo 256): a line drawing's rows are mostly what the row above is, so
    mostly zeros, and zlib at level 3 packs them within a few per cent of Pillow's encoder, which
    tries five filters on every row and takes three to four times as long (0.13 s of CPU for
    draw_m's four figures)."""
    rows, columns, _ = rgba.shape
    pixels = rgba.reshape(rows, columns * 4)
    filtered = np.empty((rows, columns * 4 + 1), np.uint8)
    filtered[:, 0] = 2  # "Up"; the first row's row above is zeros (the PNG specification)
    filtered[0, 1:] = pixels[0]
    np.subtract(pixels[1:], pixels[:-1], out=filtered[1:, 1:])
    per_metre = round(dpi / 0.0254)
    software = f"Matplotlib version{matplotlib.__version__}, https://matplotlib.org/"
    return b"".join(
        [
            b"\x89PNG\r\n\x1a\n",
            _chunk(b"IHDR", struct.pack(">IIBBBBB", columns, rows, 8, 6, 0, 0, 0)),  # 8-bit RGBA
            _chunk(b"pHYs", struct.pack(">IIB", per_metre, per_metre, 1)),
            _chunk(b"tEXt", b"Software\0" + software.encode("latin-1")),
            _chunk(b"IDAT", zlib.compress(filtered, 3)),
            _chunk(b"IEND", b""),
        ]
    )


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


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


@unhinted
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


@unhinted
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


@unhinted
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


@unhinted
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


@unhinted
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


@unhinted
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


# ------------------------------------------------------------------------------- coupling estimate
# The figure of a run's coupling estimate (cosim/engine/coupling.py), results/<scenario>/coupling_error.png.
# Left: per Real connection, the RMS and the maximum of its coupling defect (zero for a connection
# whose source had published for the target's step before the target took it: nothing was
# extrapolated), for the MOST_BARS connections of the largest maximum at most (in the system's order;
# a larger system's others are in summary.json and the report's table). Right: the energy residual
# of each power bond along the run.
MOST_BARS = 24  # rows of names that stay readable at 7 pt in the figure's height


def shown_connections(connections: dict, most: int = MOST_BARS) -> list[str]:
    """The names of the connections the figure shows: of those that took steps, the ``most`` with
    the largest maximum defect (the first in the system's order among equal ones), in the system's
    order."""
    names = [n for n, c in connections.items() if c["steps"]]
    largest = sorted(range(len(names)), key=lambda k: -connections[names[k]]["defect_max"])[:most]
    return [names[k] for k in sorted(largest)]


@unhinted
def coupling_error(coupling: dict, trace: tuple[np.ndarray, np.ndarray], bond_names: list[str], path: Path) -> Path:
    """``coupling``: the summary's "coupling" section; ``trace``: History.residual_trace()."""
    fig = agg_figure(figsize=(12, 4.8))
    ax, ax_e = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    names = shown_connections(coupling["connections"])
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
    ax.xaxis.set_minor_formatter(NullFormatter())  # under a decade, matplotlib's labels overlap
    ax.set_yticks(y)
    ax.set_yticklabels(names, fontsize=7)
    ax.invert_yaxis()
    stepped = sum(1 for c in coupling["connections"].values() if c["steps"])
    more = f"; the {len(names)} largest of {stepped}, all in summary.json" if stepped > len(names) else ""
    ax.set_xlabel(f"coupling defect per step (the signal's unit){more}")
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

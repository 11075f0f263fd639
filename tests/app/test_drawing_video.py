"""The drawing video (cosim/mrobot/plots/): the letter fills the panel that shows it square-on, the ink
is laid only while the pen is down, frames go to the drawing, and the file is a small 1280x720 MP4."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import to_rgb

from cosim.mrobot import plots
from cosim.mrobot.scenarios import evaluate


@pytest.fixture(scope="module")
def run():
    result, _ = evaluate("draw_m")
    t = result.table
    stack = lambda prefix: np.column_stack([t[f"{prefix}[{k}]"] for k in (1, 2, 3)])  # noqa: E731
    return t["time"], stack("arm.q"), stack("arm.p"), stack("sup.p_ref"), t["sup.phase"]


@pytest.fixture(scope="module")
def frames(run):
    t, q, p, p_ref, phase = run
    return plots.DrawingFrames(t, q, p, p_ref, 0.30, 0.30, phase)


def ink_pixels(frames, k):
    """Rows and columns of the trace-coloured pixels of frame k inside the letter's axes, and the
    axes' size in pixels."""
    image = np.asarray(frames.render(k))[:, :, :3].astype(int)
    height = image.shape[0]
    x0, y0, x1, y1 = np.round(frames.letter_axes.get_window_extent().extents).astype(int)
    panel = image[height - y1 : height - y0, x0:x1]  # display y runs up, image rows down
    ink = np.all(np.abs(panel - np.array(to_rgb(plots.INK)) * 255) < 12, axis=2)
    rows, cols = np.nonzero(ink)
    return rows, cols, panel.shape[:2]


def test_the_drawn_letter_covers_most_of_its_panel(frames, run):
    last_drawing = int(np.flatnonzero(frames.pen_down)[-1])
    rows, cols, (h, w) = ink_pixels(frames, last_drawing)
    assert rows.size > 1000
    covered = (rows.max() - rows.min() + 1) * (cols.max() - cols.min() + 1) / (h * w)
    assert covered >= 0.5, covered
    assert frames.fig.canvas.get_width_height() == plots.VIDEO_SIZE


def test_ink_only_while_the_pen_is_down(frames):
    first_drawing = int(np.flatnonzero(frames.pen_down)[0])
    before, *_ = ink_pixels(frames, first_drawing - 1)  # approach, pen up
    assert before.size == 0
    halfway, *_ = ink_pixels(frames, first_drawing + int(frames.pen_down.sum()) // 2)
    done, *_ = ink_pixels(frames, len(frames.t) - 1)  # back home: the letter stays drawn
    assert 0 < halfway.size < done.size


def test_frames_go_to_the_drawing(run, frames):
    t = run[0]
    idx = plots.frame_indices(t, frames.pen_down, fps=20.0, speed=2.0, idle_speed=8.0)
    drawing_time = float(np.sum(np.diff(t)[frames.pen_down[:-1]]))
    drawing_frames = int(np.sum(frames.pen_down[idx]))
    assert drawing_frames == pytest.approx(drawing_time / 2.0 * 20.0, abs=2)
    assert len(idx) - drawing_frames == pytest.approx((t[-1] - drawing_time) / 8.0 * 20.0, abs=2)
    assert idx[-1] == len(t) - 1 and np.all(np.diff(idx) > 0)


def test_the_video_is_a_small_1280x720_mp4(run, tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    t, q, p, p_ref, phase = run
    path = plots.animation(t, q, p, p_ref, 0.30, 0.30, tmp_path / "drawing", phase)
    assert path.suffix == ".mp4" and 20_000 < path.stat().st_size < 1_000_000
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    reader.close()
    assert tuple(meta["size"]) == plots.VIDEO_SIZE
    n_frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(path))
    assert n_frames == len(plots.frame_indices(t, np.rint(phase) == plots.PEN_DOWN))


def test_the_arm_is_drawn_where_mplot3d_projects_it(frames, run):
    """The arm and the pen are projected to pixels once; mplot3d projecting a 3-D line of the same
    points in the same axes puts them within a hundredth of a pixel of that."""
    from matplotlib.backends.backend_agg import RendererAgg

    t, q, p, _, _ = run
    arm = np.stack(plots.arm_points(q, 0.30, 0.30) + (p,), axis=1)
    ax = frames.arm_axes
    scratch = RendererAgg(*plots.VIDEO_SIZE, frames.fig.dpi)  # the video's canvas stays as it is
    for k in (0, len(t) // 2, len(t) - 1):
        (line,) = ax.plot(*arm[k].T)
        line.draw(scratch)  # a Line3D projects its points as it draws
        line.remove()
        assert np.allclose(ax.transData.transform(line.get_xydata()), frames.arm[k], atol=0.01)
    (line,) = ax.plot(*p.T)
    line.draw(scratch)
    line.remove()
    assert np.allclose(ax.transData.transform(line.get_xydata()), frames.pen3, atol=0.01)


def test_a_frame_is_the_same_whichever_frame_came_before(frames):
    """Each frame puts back only the boxes the frame before drew in: nothing of the arm, the pen
    or the header before stays behind (a longer time, the other phase's name)."""
    returning = int(np.flatnonzero(frames.phase == 2)[0])  # the pen up from here on: the saved trace stays
    assert frames.t[returning] < 10.0 < frames.t[-1]
    frames.render(0)  # an earlier frame than the one before: drawn from the bare background
    frames.render(returning + 1)
    after_the_next_sample = np.asarray(frames.render(returning)).copy()
    frames.render(len(frames.t) - 1)  # the arm back home, "done", a clock of one digit more
    assert np.array_equal(np.asarray(frames.render(returning)), after_the_next_sample)


def test_an_encoder_that_fails_is_an_error_and_leaves_no_file(frames, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    with pytest.raises(RuntimeError, match=r"ffmpeg failed \(exit status [1-9]\d*\) writing .*-r 0 "):
        plots.write_video(frames, [0, 1, 2], tmp_path / "drawing", fps=0.0)  # ffmpeg refuses a rate of 0
    assert list(tmp_path.iterdir()) == []


def test_frames_reach_the_encoder_as_ffmpeg_would_convert_them(frames):
    """Yuv420 converts only the tiles a frame changed (within the boxes the frame says it drew
    in): the result is that of converting the whole frame afresh, and ffmpeg's own RGBA conversion
    within a level of luma (chroma is filtered a little differently: within a few levels, on a few
    pixels)."""
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    import subprocess

    frames.render(0)
    size, incremental = plots.VIDEO_SIZE, plots.Yuv420(*plots.VIDEO_SIZE)
    for k in range(0, len(frames.t), 500):
        planes = incremental(frames.render(k), frames.changed).copy()
    rgba = bytes(frames.render(k))
    assert np.array_equal(planes, plots.Yuv420(*size)(rgba))
    ffmpeg = subprocess.run(
        [
            imageio_ffmpeg.get_ffmpeg_exe(),
            "-loglevel",
            "error",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgba",
            "-s",
            f"{size[0]}x{size[1]}",
            "-i",
            "-",
            "-pix_fmt",
            "yuv420p",
            "-f",
            "rawvideo",
            "-",
        ],
        input=rgba,
        capture_output=True,
        check=True,
    ).stdout
    diff = np.abs(np.frombuffer(ffmpeg, np.uint8).astype(int) - planes)
    luma = size[0] * size[1]
    assert diff[:luma].max() <= 1 and diff[luma:].max() <= 8 and diff[luma:].mean() < 0.05
    with pytest.raises(ValueError, match="multiples of 8"):
        plots.Yuv420(1281, 720)

"""cosim/mrobot/render.py: the figures of a run drawn in processes forked from one warm process; the
caller gets the paths, a drawing's failure as an error, and never imports matplotlib itself."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from cosim.mrobot import plots
from cosim.mrobot.render import RenderPool, collect, inline
from helpers import ROOT


def test_jobs_draw_in_the_pool_and_give_their_paths(tmp_path):
    t = np.linspace(0.0, 1.0, 101)
    err = np.column_stack([np.sin(t), np.cos(t), t]) * 1e-6
    with RenderPool() as draw:
        jobs = [draw("joint_errors", t, err, tmp_path / f"e{k}.png") for k in range(3)]
        paths = collect(jobs)
    assert paths == [tmp_path / f"e{k}.png" for k in range(3)]
    assert all(p.stat().st_size > 5_000 for p in paths)
    assert collect([inline("joint_errors", t, err, tmp_path / "here.png")]) == [tmp_path / "here.png"]


def test_a_failing_drawing_is_raised_with_its_traceback(tmp_path):
    with RenderPool() as draw:
        bad = draw("joint_errors", np.zeros(3), np.zeros((4, 3)), tmp_path / "bad.png")
        good = draw("joint_errors", np.zeros(4), np.zeros((4, 3)), tmp_path / "good.png")
        with pytest.raises(RuntimeError, match="(?s)drawing a figure failed.*ValueError: x and y must have same first"):
            bad.get()
        assert good.get().is_file()  # the other jobs are not affected
    assert not (tmp_path / "bad.png").exists()


def _drawing_process():  # a job: the process that drew it
    return os.getpid()


def _worker_dies():  # a job that ends the process drawing it
    os._exit(3)


@pytest.mark.parametrize("workers", [1, 2])
def test_jobs_are_drawn_by_at_most_the_workers_asked_for_one_after_another(monkeypatch, workers):
    """A worker draws jobs one after another (what the first job in a process costs is paid once a
    worker): five jobs, ``workers`` processes at most, none of them the warm process or this one."""
    monkeypatch.setattr(plots, "drawing_process", _drawing_process, raising=False)
    with RenderPool(workers=workers) as draw:
        pids = collect([draw("drawing_process") for _ in range(5)])
        warm = draw._server.pid
    assert 1 <= len(set(pids)) <= workers and not {os.getpid(), warm} & set(pids)


def test_a_worker_that_dies_fails_its_job_and_the_next_jobs_are_drawn(monkeypatch, tmp_path):
    monkeypatch.setattr(plots, "worker_dies", _worker_dies, raising=False)
    t = np.linspace(0.0, 1.0, 101)
    with RenderPool(workers=1) as draw:
        dead = draw("worker_dies")
        after = draw("joint_errors", t, np.column_stack([t, t, t]), tmp_path / "after.png")
        with pytest.raises(RuntimeError, match="the process drawing job 0 died"):
            dead.get()
        assert after.get() == tmp_path / "after.png"  # drawn by a worker forked after the death
    assert (tmp_path / "after.png").stat().st_size > 5_000


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="waits on Linux pidfds")
def test_a_caller_that_dies_takes_the_warm_process_and_its_workers_with_it():
    """A command killed while its figures draw (SIGKILL, no handler runs) leaves no render process
    behind: the warm process sees its caller's end of their pipe close, stops its workers, ends."""
    code = (
        "import os, sys\n"
        "from cosim.mrobot import plots, render\n"
        "never, kept = os.pipe()\n"
        "def stuck():  # a job that never ends by itself: it reads a pipe nobody writes\n"
        "    print('worker', os.getpid(), flush=True)\n"
        "    os.read(never, 1)\n"
        "plots.stuck = stuck\n"
        "pool = render.RenderPool(workers=1)\n"
        "pool('stuck')\n"
        "print('warm', pool._server.pid, flush=True)\n"
        "sys.stdin.read()\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code], cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    pids = dict(proc.stdout.readline().split() for _ in range(2))
    assert set(pids) == {"worker", "warm"}
    ends = {name: os.pidfd_open(int(pid)) for name, pid in pids.items()}  # readable once it has ended
    proc.kill()
    proc.wait()
    left = _left_running(ends, within=60.0)
    for name in left:
        os.kill(int(pids[name]), signal.SIGKILL)
    for fd in ends.values():
        os.close(fd)
    assert not left, f"left behind: {', '.join(f'{name} {pids[name]}' for name in left)}"


def _left_running(ends: dict[str, int], within: float) -> list[str]:
    """The processes (name -> pidfd) that have not ended ``within`` seconds: waits on their pidfds,
    which become readable when each process ends."""
    deadline, waiting = time.monotonic() + within, dict(ends)
    while waiting and (remaining := deadline - time.monotonic()) > 0:
        ended, _, _ = select.select(list(waiting.values()), [], [], remaining)
        waiting = {name: fd for name, fd in waiting.items() if fd not in ended}
    return sorted(waiting)


@pytest.mark.parametrize(
    "scenario, figure",
    [
        ("energy", "energy.png"),
        # a system file of the user's: the coupling figure only, drawn in the pool all the same
        (str(ROOT / "cosim" / "mrobot" / "systems" / "pendulum.toml"), "coupling_error.png"),
    ],
)
def test_the_main_process_never_imports_matplotlib(scenario, figure, tmp_path):
    code = (
        "import sys; from cosim.mrobot.scenarios import run_scenario; "
        f"run_scenario({scenario!r}, {str(tmp_path)!r}, {{'stop_time': 0.5}}, False); "
        "print('matplotlib' in sys.modules)"
    )
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "False" and (tmp_path / figure).stat().st_size > 10_000


def test_a_pool_given_no_job_is_stopped_on_leaving_not_told_to_finish():
    """A run that turns out to draw nothing (a system file without connections) does not wait for
    the warm process's import of matplotlib: it is stopped (SIGTERM: during its import,
    or its handler after it, exit status 1), never told to finish (which ends it with 0)."""
    pool = RenderPool()
    with pool:
        pass
    assert pool._server.exitcode in (-signal.SIGTERM, 1)


def test_the_pool_starts_before_the_master_and_fmpy_are_imported(tmp_path):
    """The warm process imports matplotlib while the command imports fmpy and the master and runs:
    when the pool forks, the command has imported the scenarios (numpy) and no more, so matplotlib's
    import is not added to theirs."""
    code = (
        "import sys; from cosim.mrobot import render, scenarios\n"
        "forked = []\n"
        "class Pool(render.RenderPool):\n"
        "    def __init__(self, **options):\n"
        "        forked.append(sorted(m for m in sys.modules if m.startswith(('fmpy', 'cosim.engine', 'cosim.fmi'))))\n"
        "        super().__init__(**options)\n"
        "scenarios.RenderPool = Pool\n"
        f"scenarios.run_scenario('energy', {str(tmp_path)!r}, {{'stop_time': 0.1}}, False, report=False)\n"
        "print(forked)"
    )
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[[]]"


def test_the_coupling_figure_is_handed_over_right_after_the_longest_job(monkeypatch, tmp_path):
    """A scenario hands its longest job first (draw_m: the video); the coupling figure, the run's
    second longest, goes next, so that on two cores the two start at once. With one worker the
    jobs draw one after another in the order they were handed over."""
    from cosim.mrobot import render
    from cosim.mrobot.scenarios import run_scenario

    monkeypatch.setattr(render, "_cpus", lambda: 1)
    _, summary = run_scenario("draw_m", tmp_path, {"stop_time": 0.5}, progress=False, report=False)
    order = [j["job"] for j in sorted(summary["rendering"]["jobs"], key=lambda j: j["start_s"])]
    assert order == ["animation", "coupling_error", "drawn_path", "joint_tracking", "joint_errors"]
    assert summary["figures"][-1] == "coupling_error.png" and (tmp_path / "coupling_error.png").stat().st_size > 10_000


def test_the_pool_reports_where_its_time_went(tmp_path):
    t = np.linspace(0.0, 1.0, 101)
    with RenderPool() as draw:
        collect([draw("joint_errors", t, np.column_stack([t, t, t]), tmp_path / f"e{k}.png") for k in range(2)])
        report = draw.report()
    assert report["matplotlib_import_s"] > 0 and report["ready_s"] >= report["matplotlib_import_s"]
    assert report["warm_up_s"] < 0.01  # nothing asked for
    assert [j["job"] for j in report["jobs"]] == ["joint_errors"] * 2
    assert all(j["cpu_s"] > 0 and 0 < j["start_s"] < j["end_s"] for j in report["jobs"])


def test_the_warm_process_finds_the_video_encoder_once_for_its_jobs(monkeypatch):
    """RenderPool(warm_up=...): the warm process calls them after its import, before any job, and
    says how long it took; a job forked after it has the answer (find_encoder's cache) without
    looking again."""

    def encoder_and_cache_hits():  # a job: the encoder, and how often the cache answered in the job
        return plots.find_encoder(), plots.find_encoder.cache_info().hits

    plots.find_encoder.cache_clear()  # this process may have looked already: the warm one must
    monkeypatch.setattr(plots, "encoder_and_cache_hits", encoder_and_cache_hits, raising=False)
    with RenderPool(warm_up=("find_encoder",)) as draw:
        found, hits = draw("encoder_and_cache_hits").get()
        report = draw.report()
    assert found == plots.find_encoder() and found is not None
    assert report["warm_up_s"] > 0 and report["ready_s"] >= report["matplotlib_import_s"] + report["warm_up_s"]
    assert hits == 1  # the job had the warm process's answer: it did not run `ffmpeg -version` again


def test_lines_over_time_keep_every_pixel_column_extremes():
    """pixel_samples (M4): a noisy 20000-sample line keeps, in each of 500 columns, the first, last,
    lowest and highest sample, so the thinned line spans in every column what the whole one does."""
    rng = np.random.default_rng(1)
    t = np.concatenate([[0.0], np.sort(rng.uniform(0.0, 12.0, 19_998)), [12.0]])
    y = np.cumsum(rng.normal(size=t.size))
    keep = plots.pixel_samples(t, y, 500)
    assert keep.size <= 4 * 500 and keep[0] == 0 and keep[-1] == t.size - 1 and np.all(np.diff(keep) > 0)
    column = np.minimum((t * (500 / 12.0)).astype(int), 499)
    for c in range(0, 500, 7):
        whole, kept = y[column == c], y[keep][column[keep] == c]
        assert kept.min() == whole.min() and kept.max() == whole.max()
    assert np.array_equal(plots.pixel_samples(t[:1000], y[:1000], 500), np.arange(1000))  # short: whole


def test_thinned_figures_look_like_the_whole_ones(tmp_path):
    """A figure of 12000-sample lines drawn from the thinned samples: the same picture, up to the
    antialiasing of the lines' edges."""
    from PIL import Image

    t = np.linspace(0.0, 12.0, 12_001)
    err = np.column_stack([np.sin(7 * t) * np.exp(-t), np.cos(3 * t), np.sin(40 * t) * 0.1]) * 1e-8
    thinned = plots.joint_errors(t, err, tmp_path / "thinned.png")
    original = plots.figures.over_time  # the name the figure functions call (the package's is a copy)
    try:
        plots.figures.over_time = lambda fig, t, y: (t, y)
        whole = plots.joint_errors(t, err, tmp_path / "whole.png")
    finally:
        plots.figures.over_time = original
    a, b = (np.asarray(Image.open(p), dtype=int) for p in (thinned, whole))
    differ = np.abs(a - b).max(axis=2)
    assert np.any(differ > 0)  # the whole lines were drawn: not the same file twice
    assert np.mean(differ > 0) < 0.1 and np.mean(differ > 48) < 1e-4  # of 255 levels: edges' shading only


def test_a_figure_is_written_with_the_pixels_and_chunks_savefig_writes(tmp_path):
    """figures._save's own PNG encoder: decoded, the pixels savefig's (Pillow's) file holds, the
    same resolution and software chunks, a size within a few per cent of it."""
    from PIL import Image

    t = np.linspace(0.0, 12.0, 12_001)
    q = np.column_stack([np.sin(t), np.cos(2 * t), 0.3 * t])
    ours = plots.joint_tracking(t, q + 1e-3, q, tmp_path / "ours.png")
    original = plots.figures._save
    try:
        plots.figures._save = lambda fig, path: fig.savefig(path, dpi=plots.SAVE_DPI) or path
        theirs = plots.joint_tracking(t, q + 1e-3, q, tmp_path / "theirs.png")
    finally:
        plots.figures._save = original
    a, b = Image.open(ours), Image.open(theirs)
    assert (a.format, a.mode, a.size) == ("PNG", "RGBA", (8 * plots.SAVE_DPI, 7 * plots.SAVE_DPI))
    assert np.array_equal(np.asarray(a), np.asarray(b))
    assert a.info == b.info  # {"dpi": ..., "Software": "Matplotlib version..."}
    assert ours.stat().st_size < 1.15 * theirs.stat().st_size

"""Plots of the drive design and its verification (written to results/drive/ by default)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cosim.mrobot.plots import agg_figure

from .design import margins, response

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "results" / "drive"


def _grid(sys, f_low: float = 1.0, n: int = 600) -> np.ndarray:
    return np.geomspace(f_low, 0.4999 / sys.dt, n)


def bode_axes(title: str):
    fig = agg_figure(figsize=(7, 6))
    ax_m, ax_p = fig.subplots(2, 1, sharex=True)
    fig.suptitle(title, fontsize=10)
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
        ax.set_xscale("log")
    ax_m.set_ylabel("magnitude [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    return fig, ax_m, ax_p


def _bode_curve(ax_m, ax_p, sys, f, **style):
    r = response(sys, f)
    ax_m.plot(f, 20 * np.log10(np.abs(r)), **style)
    ax_p.plot(f, np.degrees(np.unwrap(np.angle(r))), **style)


def plot_loop(name: str, L, T, target, out: Path = RESULTS) -> Path:
    """Open-loop Bode with crossover, phase margin and gain margin marked, closed loop beside."""
    m = margins(L)
    fig, ax_m, ax_p = bode_axes(
        f"{name} loop at {L.dt * 1e6:.0f} us\nPM {m['pm_deg']:.1f} deg at "
        f"{m['f_gc_hz']:.0f} Hz (target {target.crossover_hz:.0f} Hz, >= "
        f"{target.pm_min_deg:.0f} deg), GM {m['gm_db']:.1f} dB"
    )
    f = _grid(L, f_low=target.crossover_hz / 200)
    _bode_curve(ax_m, ax_p, L, f, color="C0", label="open loop L")
    _bode_curve(ax_m, ax_p, T, f, color="C1", label="closed loop")
    ax_m.axhline(0, color="k", lw=0.8)
    ax_p.axhline(-180, color="k", lw=0.8)
    ax_m.axvline(m["f_gc_hz"], color="C2", ls="--", lw=0.8)
    ax_p.axvline(m["f_gc_hz"], color="C2", ls="--", lw=0.8)
    ax_p.annotate(f"PM {m['pm_deg']:.1f} deg", (m["f_gc_hz"], -180 + m["pm_deg"]), color="C2")
    ax_m.legend()
    return _save(fig, out / f"{name}_loop_bode.png")


def plot_measured_bode(name: str, predicted, f_meas, h_meas, out: Path = RESULTS) -> Path:
    """Predicted closed-loop Bode (line) with the FMU's measured points (markers)."""
    fig, ax_m, ax_p = bode_axes(f"{name} loop: FMU measurement over the python-control prediction")
    f = _grid(predicted, f_low=min(f_meas) / 10)
    _bode_curve(ax_m, ax_p, predicted, f, color="C0", label="predicted (sampled-data model)")
    pred = response(predicted, f_meas)
    phase_ref = np.degrees(np.unwrap(np.angle(response(predicted, np.geomspace(f[0], max(f_meas), 400)))))
    # measured phase put on the predicted curve's branch
    branch = np.interp(f_meas, np.geomspace(f[0], max(f_meas), 400), phase_ref)
    ph = np.degrees(np.angle(h_meas / pred)) + branch
    ax_m.plot(f_meas, 20 * np.log10(np.abs(h_meas)), "o", color="C3", label="measured through the FMU")
    ax_p.plot(f_meas, ph, "o", color="C3")
    ax_m.legend()
    return _save(fig, out / f"{name}_measured_bode.png")


def plot_step(
    name: str, t_pred, y_pred, t_meas, y_meas, unit: str, out: Path = RESULTS, stem: str | None = None
) -> Path:
    """Predicted step response (line), with the FMU's samples (dots) if given."""
    fig = agg_figure(figsize=(7, 4))
    ax = fig.subplots()
    ax.plot(np.asarray(t_pred) * 1e3, y_pred, "-", label="predicted")
    if len(t_meas):
        ax.plot(np.asarray(t_meas) * 1e3, y_meas, ".", ms=3, label="FMU")
    ax.set_xlabel("time [ms]")
    ax.set_ylabel(unit)
    ax.set_title(f"{name} loop step response")
    ax.grid(True, alpha=0.3)
    ax.legend()
    return _save(fig, out / f"{stem or name}_step.png")


def plot_tracking(t, q_ref, q, out: Path = RESULTS, title: str = "") -> Path:
    """Pendulum position following the reference, and the error."""
    fig = agg_figure(figsize=(7, 6))
    ax, ax_e = fig.subplots(2, 1, sharex=True)
    ax.plot(t, q_ref, label="reference q_ref")
    ax.plot(t, q, "--", label="pendulum q")
    ax.set_ylabel("joint angle [rad]")
    ax.set_title(title or "Drive in position mode: pendulum angle and tracking error")
    ax.legend()
    ax_e.plot(t, (np.asarray(q_ref) - np.asarray(q)) * 1e6)
    ax_e.set_ylabel("error q_ref - q [urad]")
    ax_e.set_xlabel("time [s]")
    for a in (ax, ax_e):
        a.grid(True, alpha=0.3)
    return _save(fig, out / "pendulum_tracking.png")


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path

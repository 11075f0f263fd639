"""The bouncing ball of TestBouncingBall (models_src/TestBouncingBall) solved by hand: the times of
its events and its state between them, from the free fall h(s) = h + v s - g s^2 / 2 between events
(the next bounce the later root of h(s) = 0 unless the kick comes first)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class Analytic:
    bounces: list[float]  # [s] every bounce, the last one ending the simulation
    kick: float | None  # [s] the kick, if it comes before the end

    @property
    def end(self) -> float:
        return self.bounces[-1]


def analytic(h0, g, e, t_kick, dv_kick, h_min) -> Analytic:
    t, h, v, kick, bounces = 0.0, h0, 0.0, None, []
    while True:
        fall = (v + math.sqrt(v * v + 2.0 * g * h)) / g
        if kick is None and t_kick < t + fall:
            s = t_kick - t
            h, v, t, kick = h + v * s - g * s * s / 2.0, v - g * s + dv_kick, t_kick, t_kick
            continue
        t, h, v = t + fall, 0.0, -e * (v - g * fall)
        bounces.append(t)
        if v * v / (2.0 * g) < h_min:
            return Analytic(bounces, kick)


def analytic_state(p: dict, time: float) -> tuple[float, float, int]:
    """(h, v, bounces) at ``time`` (before the end), from the event times and the free fall."""
    a = analytic(**p)
    events = sorted([(b, "bounce") for b in a.bounces] + ([(a.kick, "kick")] if a.kick is not None else []))
    t, h, v, n = 0.0, p["h0"], 0.0, 0
    for when, kind in events:
        if when > time:
            break
        s = when - t
        h, v, t = max(0.0, h + v * s - p["g"] * s * s / 2.0), v - p["g"] * s, when
        if kind == "kick":
            v += p["dv_kick"]
        else:
            h, v, n = 0.0, -p["e"] * v, n + 1
    s = time - t
    return h + v * s - p["g"] * s * s / 2.0, v - p["g"] * s, n

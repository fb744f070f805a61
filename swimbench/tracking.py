"""A gait tracked by shape feedback: the trajectory-optimisation side's closed-loop controller.

An open-loop gait policy (:class:`swimbench.gaits.GaitPolicy`) plays alpha(t) by the clock; after a
disturbance it keeps replaying velocities from the wrong place. :class:`ShapeTracker` instead reads
the gait's phase off the current shape and pulls the shape back onto the loop:

    t*  = the gait time whose shape alpha(t*) is nearest alpha_now (searched around the previous
          estimate advanced by dt, then refined by Gauss-Newton on |alpha(t) - alpha_now|^2),
    a   = (alpha(t* + dt) - alpha(t*)) / dt  +  gain (alpha(t*) - alpha_now),   clipped to +-v_max,

the gait's own secant velocity at that phase plus a proportional correction (gain in 1/s). On the
loop the correction is zero and the action is the open-loop one, so in the unperturbed environment
the tracker swims the gait (tested to float tolerance). The first estimate is a global search
over the loop. Heading and position are not fed back: the task rewards x, and a gait has no
steering input; the robustness track measures what that costs.
"""

from __future__ import annotations

import numpy as np

from swimbench.gaits import FourierGait
from swimbench.protocol import DT, V_MAX

#: Loop samples for the phase search; the Gauss-Newton refinement removes the grid's error.
SAMPLES = 1024


class ShapeTracker:
    """Closed-loop tracking of ``gait`` (a policy: observation (4,) -> joint velocities (2,)).

    :param gait: the gait to track (e.g. an Optimal-3 gait from ``swimbench optimise``).
    :param gain: proportional gain of the pull back onto the loop, 1/s.
    :param dt: environment step, s. :param v_max: joint speed limit, rad/s.
    :param window: fraction of the period searched either side of the predicted phase.
    """

    def __init__(self, gait: FourierGait, gain: float = 5.0, dt: float = DT,
                 v_max: float = V_MAX, window: float = 0.125):
        if not (np.isfinite(gain) and gain >= 0):
            raise ValueError(f"gain must be a non-negative number (1/s), got {gain!r}")
        self.gait, self.gain, self.dt, self.v_max = gait, float(gain), float(dt), float(v_max)
        self.period = gait.period
        self._times = np.arange(SAMPLES) * self.period / SAMPLES
        self._loop = gait(self._times)  # (SAMPLES, 2)
        self._half_window = max(1, int(window * SAMPLES))
        self.reset()

    def reset(self) -> None:
        """Forget the phase estimate (a new episode starts with a global search)."""
        self._phase: float | None = None

    def phase(self, alpha: np.ndarray) -> float:
        """The gait time t* in [0, period) whose shape is nearest ``alpha`` (rad)."""
        if self._phase is None:
            candidates = np.arange(SAMPLES)
        else:
            centre = int(round((self._phase + self.dt) / self.period * SAMPLES))
            candidates = np.arange(centre - self._half_window, centre + self._half_window + 1)
        rows = self._loop[candidates % SAMPLES]
        t = float(self._times[candidates[np.argmin(np.sum((rows - alpha) ** 2, axis=1))]
                              % SAMPLES])
        for _ in range(3):  # Gauss-Newton on |alpha(t) - alpha_now|^2
            velocity = self.gait.velocity(t)
            norm = float(velocity @ velocity)
            if norm == 0.0:
                break
            t -= float((self.gait(t) - alpha) @ velocity) / norm
        return t % self.period

    def __call__(self, obs) -> np.ndarray:
        alpha = np.asarray(obs, dtype=float)[:2]
        t = self._phase = self.phase(alpha)
        here = self.gait(t)
        action = (self.gait(t + self.dt) - here) / self.dt + self.gain * (here - alpha)
        return np.clip(action, -self.v_max, self.v_max)

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self(obs), state

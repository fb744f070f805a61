"""Deterministic evaluation: one episode of a policy in the Gymnasium environment.

The environment is deterministic from a fixed initial state, so one episode is the exact score of
a deterministic policy; there is nothing to average.
"""

from __future__ import annotations

import numpy as np

from swimbench.env import SwimmerEnv
from swimbench.protocol import DT


def run_episode(policy, swimmer="low", task: str = "distance", *, record: bool = False,
                seed: int = 0, **env_kwargs) -> dict:
    """Play ``policy`` for one episode of :class:`swimbench.env.SwimmerEnv` (the environment
    ``gym.make("swimbench/Swimmer-v0", ...)`` builds, here built directly so that
    ``env_kwargs`` may hold its own ``max_steps``).

    :param policy: callable observation (4,) -> action (2,) in rad/s, or an object with an SB3-style
        ``predict(obs, deterministic=True)``.
    :param swimmer: ``"low"``, ``"high"`` or a :class:`swimbench.model.Swimmer`.
    :param task: ``"distance"`` or ``"energy"``.
    :param seed: the reset seed; it matters only with a ``perturbation`` in ``env_kwargs`` (the
        unperturbed environment is deterministic). A policy with a ``reset()`` method (a stateful
        controller) is reset before the episode.
    :param record: also return the observations (steps + 1, 4), the applied actions (steps, 2) and
        the world poses g = (x, y, theta) (steps + 1, 3).
    :return: dict with ``return``, ``distance_m`` (world x travelled, m), ``penalty``
        (beta sum ||a||^2, both tasks), ``steps`` and, with ``record``, the arrays.
    """
    env = SwimmerEnv(swimmer, task, **env_kwargs)
    act = policy if not hasattr(policy, "predict") else (
        lambda o: policy.predict(o, deterministic=True)[0])
    if hasattr(policy, "reset"):
        policy.reset()
    obs, _ = env.reset(seed=seed)
    core = env
    total = penalty = 0.0
    observations, applied, poses = [obs], [], [core.dynamics.state[0, :3].copy()]
    truncated = terminated = False
    while not (truncated or terminated):
        obs, reward, terminated, truncated, info = env.step(np.asarray(act(obs), dtype=float))
        total += reward
        penalty += info["energy_penalty"]
        if record:
            observations.append(obs)
            applied.append(info["applied_action"])
            poses.append(core.dynamics.state[0, :3].copy())
    result = {"return": float(total), "distance_m": float(info["distance_m"]),
              "penalty": float(penalty), "steps": core.elapsed_steps}
    if record:
        result.update(observations=np.array(observations), actions=np.array(applied),
                      poses=np.array(poses))
    env.close()
    return result


class ActionReplay:
    """Plays a recorded action sequence (steps, 2) rad/s open loop: at time t it returns action
    round(t / dt). The unperturbed environment is deterministic, so this replays the recorded
    episode exactly (the ceiling's actions, a policy's ``actions.json``)."""

    def __init__(self, actions, dt: float = DT):
        self.actions = np.asarray(actions, dtype=float)
        self.dt = dt

    def __call__(self, obs):
        k = int(round(float(obs[-1]) / self.dt))
        return self.actions[min(k, len(self.actions) - 1)]

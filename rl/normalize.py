"""Observation and reward normalisation as Stable-Baselines3's ``VecNormalize`` does it, for the
tuned PPO (:data:`swimbench.rl.ppo.ZOO`), alone and in a population.

The RL Baselines3 Zoo trains its tuned PPO on SB3's ``VecNormalize`` (``normalize: true``: both
observations and rewards, clipped at 10, epsilon 1e-8, its ``gamma`` set to the algorithm's). In
training mode, after every step of N swimmers with raw observations o (N, 4) and rewards r (N,):

    obs_rms.update(o);   o' = clip((o - mean) / sqrt(var + eps), -10, 10)   (float32)
    G <- gamma G + r;    ret_rms.update(G);   r' = clip(r / sqrt(var_G + eps), -10, 10)  (float32)
    G[done] = 0,

where ``update`` merges the batch's mean and (population) variance into the running ones (Chan et
al.'s parallel algorithm, SB3's ``RunningMeanStd``, starting from count 1e-4, mean 0, var 1); a
reset updates ``obs_rms`` with the first observations. The single-agent trainer wraps its
swimmers in SB3's own ``VecNormalize``; :class:`BatchedRunningMeanStd` is SB3's
``RunningMeanStd`` for K agents at once (statistics stacked on a leading agent axis, the same
floating-point operations in the same order: ``tests/test_rl_population.py`` compares them to the
bit), which :class:`swimbench.rl.population.PPOPopulation` uses per agent.

A trained policy is played on observations normalised with the statistics it ended with, frozen
(:class:`ObsNormalizer`); they are saved inside its ``policy.zip`` (as ``obs_normalization``), so
that ``swimbench evaluate`` and the bench's replay normalise as training did.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecNormalize


class BatchedRunningMeanStd:
    """K of SB3's ``RunningMeanStd`` stacked: ``mean`` and ``var`` (K, *shape), ``count`` (K,),
    float64.

    :param k: agents. :param shape: the shape of one sample (``(4,)`` observations, ``()``
        returns). :param epsilon: the initial count, SB3's 1e-4.
    """

    def __init__(self, k: int, shape: tuple[int, ...] = (), epsilon: float = 1e-4):
        self.mean = np.zeros((k, *shape))
        self.var = np.ones((k, *shape))
        self.count = np.full(k, epsilon)

    def _per_agent(self, count: np.ndarray) -> np.ndarray:
        return count.reshape(-1, *(1,) * (self.mean.ndim - 1))

    def update(self, x: np.ndarray) -> None:
        """Merge per agent a batch x (K, n, *shape) of n samples: ``RunningMeanStd.update`` of
        each agent's rows."""
        batch_mean = np.mean(x, axis=1)
        batch_var = np.var(x, axis=1)
        batch_count = x.shape[1]
        count = self._per_agent(self.count)
        delta = batch_mean - self.mean  # the operations of update_from_moments, in its order
        tot_count = count + batch_count
        new_mean = self.mean + delta * batch_count / tot_count
        m_a = self.var * count
        m_b = batch_var * batch_count
        m_2 = m_a + m_b + np.square(delta) * count * batch_count / (count + batch_count)
        self.var = m_2 / (count + batch_count)
        self.mean = new_mean
        self.count = batch_count + self.count

    def get(self, i: int) -> RunningMeanStd:
        """Agent i's statistics as SB3's ``RunningMeanStd``."""
        rms = RunningMeanStd(shape=self.mean.shape[1:])
        rms.mean, rms.var, rms.count = self.mean[i].copy(), self.var[i].copy(), float(self.count[i])
        return rms

    def set(self, i: int, rms: RunningMeanStd) -> None:
        self.mean[i], self.var[i], self.count[i] = rms.mean, rms.var, rms.count

    def select(self, indices) -> None:
        """Keep the agents ``indices`` only, in that order."""
        self.mean, self.var, self.count = (np.ascontiguousarray(a[indices])
                                           for a in (self.mean, self.var, self.count))


class ObsNormalizer:
    """Frozen observation statistics: obs -> clip((obs - mean) / sqrt(var + eps), -clip, clip)
    as float32, ``VecNormalize.normalize_obs``'s formula.

    :param mean: (4,); :param var: (4,); :param epsilon: eps; :param clip: the bound.
    """

    def __init__(self, mean, var, epsilon: float = 1e-8, clip: float = 10.0):
        self.mean, self.var = np.asarray(mean, dtype=float), np.asarray(var, dtype=float)
        self.epsilon, self.clip = float(epsilon), float(clip)

    @classmethod
    def of(cls, normalizer: VecNormalize) -> "ObsNormalizer":
        """A snapshot of a ``VecNormalize``'s current observation statistics."""
        return cls(normalizer.obs_rms.mean.copy(), normalizer.obs_rms.var.copy(),
                   normalizer.epsilon, normalizer.clip_obs)

    def __call__(self, obs) -> np.ndarray:
        obs = np.asarray(obs, dtype=float)
        return np.clip((obs - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip,
                       self.clip).astype(np.float32)

    def to_dict(self) -> dict:
        """Plain JSON values (saved in the policy's zip)."""
        return {"mean": self.mean.tolist(), "var": self.var.tolist(), "epsilon": self.epsilon,
                "clip": self.clip}

    @classmethod
    def from_dict(cls, data: dict) -> "ObsNormalizer":
        return cls(data["mean"], data["var"], data["epsilon"], data["clip"])


def normalizer_state(normalizer: VecNormalize) -> dict:
    """Everything a ``VecNormalize`` in training needs to continue exactly: both running
    statistics, the swimmers' discounted returns G and the last raw observations."""
    return {"obs_rms": (normalizer.obs_rms.mean.copy(), normalizer.obs_rms.var.copy(),
                        float(normalizer.obs_rms.count)),
            "ret_rms": (float(normalizer.ret_rms.mean), float(normalizer.ret_rms.var),
                        float(normalizer.ret_rms.count)),
            "returns": normalizer.returns.copy(), "old_obs": np.array(normalizer.old_obs)}


def restore_normalizer(normalizer: VecNormalize, state: dict) -> None:
    """Put :func:`normalizer_state`'s ``state`` into ``normalizer`` (same number of swimmers)."""
    obs, ret = normalizer.obs_rms, normalizer.ret_rms
    obs.mean, obs.var, obs.count = (np.array(state["obs_rms"][0]), np.array(state["obs_rms"][1]),
                                    state["obs_rms"][2])
    ret.mean, ret.var, ret.count = (np.array(state["ret_rms"][0]), np.array(state["ret_rms"][1]),
                                    state["ret_rms"][2])
    normalizer.returns = np.array(state["returns"])
    normalizer.old_obs = np.array(state["old_obs"])

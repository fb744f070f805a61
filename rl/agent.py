"""What the training loop (:mod:`swimbench.rl.train`) relies on in an agent, and nothing more.

Three classes satisfy it: :class:`swimbench.rl.ppo.PPOAgent` (PPO and BGPS, at either
setting), :class:`swimbench.rl.offpolicy.OffPolicyAgent` (SAC, TD3) and
:class:`swimbench.rl.phase_ddpg.PhaseDDPG`. A new learner plugs into ``swimbench learn`` and
``swimbench bench`` by offering these members, plus a constructor and a ``load_checkpoint``
class method that :mod:`swimbench.rl.train` calls for its method name.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable


@runtime_checkable
class Agent(Protocol):
    """A learner as the training loop drives it. Steps are swimmer-steps."""

    #: ``learn`` advances in whole multiples of this many steps (a PPO update, a vector step).
    step_granularity: int

    @property
    def num_timesteps(self) -> int:
        """Swimmer-steps learned so far."""

    def learn(self, steps: int) -> None:
        """Collect and train for ``steps`` more swimmer-steps (a multiple of
        ``step_granularity``), continuing the current episodes."""

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        """SB3's signature: (joint velocities in rad/s, state) for observations (4,) or (N, 4)."""

    def hyperparameters(self) -> dict:
        """The settings the agent runs with, as plain JSON values (for metrics.json)."""

    def save_checkpoint(self, path) -> None:
        """Everything needed to continue exactly (networks, optimiser, buffers, the swimmers'
        mid-episode state), written atomically; the global RNG states are the loop's."""

    def save_policy(self, path) -> None:
        """The final policy alone, in the file :mod:`swimbench.rl.runs` replays, atomically."""

"""What the training loop (:mod:`swimbench.rl.train`) relies on in a learner, and nothing more.

An :class:`Agent` is what the loop drives; a :class:`Learner` is the class a registry record
(:mod:`swimbench.methods`) names, whose class methods make, restore and replay its agents. The
built-in ones are :class:`swimbench.rl.ppo.PPOAgent` (PPO and BGPS, at either setting),
:class:`swimbench.rl.offpolicy.OffPolicyAgent` (SAC, TD3) and
:class:`swimbench.rl.phase_ddpg.PhaseDDPG`; each record names its own. A new learner plugs into
``swimbench learn`` and ``swimbench bench`` by being both and registering a record
(``docs/plugins.md``). A record that also names a population class (``Method.population``: PPO,
BGPS, phase-DDPG) is trained by that population, a single trial as a population of one; its
agents are then what the loop keeps per trial, for their evaluations, checkpoints and files, and
their ``learn`` builds a population of one too."""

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


@runtime_checkable
class Learner(Protocol):
    """What a registry record's ``agent`` (:mod:`swimbench.methods`) names: the class whose three
    class methods make, restore and replay the agents of that method. ``method`` is the record
    (its ``settings_key`` says which settings, when the class serves several); ``action_map``
    maps the box action u in [-1, 1]^2 to rad/s (``None`` for a learner that outputs rad/s)."""

    @classmethod
    def start(cls, env, action_map, seed: int, method, observation: str = "raw",
              hyperparams: dict | None = None) -> Agent:
        """A new agent on ``env`` (a :class:`~swimbench.vec_env.SwimmerVecEnv`), seeded;
        ``hyperparams`` (passed only when there are any) replace some of its settings."""

    @classmethod
    def restore(cls, path, env, action_map, method) -> Agent:
        """The agent :meth:`Agent.save_checkpoint` wrote, on a fresh ``env`` of the same size."""

    @classmethod
    def replay(cls, path, action_map, method):
        """The policy :meth:`Agent.save_policy` wrote: SB3's ``predict(obs)`` and callable
        obs -> joint velocities in rad/s."""

    @classmethod
    def granularity(cls, method, n_envs: int) -> int:
        """Optional: the agent's ``step_granularity`` with ``n_envs`` swimmers, known before it
        is made (``swimbench learn`` says how it rounds ``--steps``)."""


class SB3Agent:
    """The :class:`Agent` members an agent around one SB3 model shares (``model``, the SB3
    algorithm, and ``policy``, its physical-units player, are set by the subclass; ``name``
    is the algorithm's, for messages). On-policy learners learn in whole updates of
    ``n_steps`` steps of every swimmer; a subclass whose updates are counted otherwise
    overrides :attr:`step_granularity`."""

    name = "the learner"

    @property
    def step_granularity(self) -> int:
        return int(self.model.n_steps * self.model.n_envs)

    @property
    def num_timesteps(self) -> int:
        return self.model.num_timesteps

    def learn(self, steps: int) -> None:
        """Train for ``steps`` more environment steps (a multiple of ``step_granularity``)."""
        if steps % self.step_granularity:
            raise ValueError(f"{self.name} learns in whole updates of {self.step_granularity} "
                             f"steps")
        self.model.learn(steps, reset_num_timesteps=False)

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self.policy.predict(obs, state, episode_start, deterministic)

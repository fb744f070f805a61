"""swimbench.rl: the learners (PPO, BGPS, phase-DDPG) and the training loop behind ``swimbench learn``.

- :mod:`swimbench.rl.ppo`: PPO on Stable-Baselines3 at the PPO paper's settings, the action map
  from SB3's box action to joint velocities, and the agent the loop drives;
- :mod:`swimbench.rl.bgps`: the BGPS residual on a baseline gait;
- :mod:`swimbench.rl.phase_ddpg`: phase-DDPG in torch;
- :mod:`swimbench.rl.train`: :class:`LearnConfig` and :func:`train`, the training loop;
- :mod:`swimbench.rl.runs`: run folders, their files, and replaying a finished run's policy.

Python API: ``from swimbench.rl.train import LearnConfig, train`` (see :mod:`swimbench.rl.train`).
This package imports nothing heavy itself, so ``swimbench --help`` stays fast.
"""

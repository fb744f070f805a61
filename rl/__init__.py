"""swimbench.rl: the learners (PPO, BGPS, phase-DDPG; PPO-tuned, BGPS-tuned, SAC, TD3) and the
training loop behind ``swimbench learn``.

- :mod:`swimbench.rl.ppo`: PPO on Stable-Baselines3 at the PPO paper's settings and at the RL
  Baselines3 Zoo's tuned Swimmer settings, and the agent the loop drives
  (:mod:`swimbench.rl.actions`: the map from SB3's box action to joint velocities;
  :mod:`swimbench.rl.normalize`: the tuned PPO's observation and reward normalisation);
- :mod:`swimbench.rl.offpolicy`: SB3's SAC and TD3 at the Zoo's Swimmer settings;
- :mod:`swimbench.rl.bgps`: the BGPS residual on a baseline gait;
- :mod:`swimbench.rl.phase_ddpg`: phase-DDPG in torch;
- :mod:`swimbench.rl.train`: :class:`LearnConfig` and :func:`train`, the training loop;
- :mod:`swimbench.rl.runs`: run folders, their files, and replaying a finished run's policy.

Python API: ``from swimbench.rl.train import LearnConfig, train`` (see :mod:`swimbench.rl.train`).
This package imports nothing heavy itself, so ``swimbench --help`` stays fast.
"""

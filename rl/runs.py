"""Training-run folders: their files, their state, and replaying the policy a finished run saved.

A run folder (``swimbench learn --out``, default ``results/learn/{run_name}``) holds:

=================  ===============================  ============================================
file               written                          content
=================  ===============================  ============================================
``config.json``    at the start                     the resolved :class:`LearnConfig` as a dict
``baseline.json``  at the start (BGPS, BGPS-tuned)  the baseline gait, so the folder stands alone
``curve.csv``      after every evaluation           steps, wall_time_s, return, distance_m,
                                                    penalty: one deterministic episode per row
``checkpoint/``    every ``checkpoint_every`` steps ``latest.json`` (the commit point: counters,
                                                    the curve so far) and the agent and RNG
                                                    files it names
``policy.*``       at the end                       the final policy, in the file the method's
                                                    registry record names (``policy_file``:
                                                    the SB3 zip for the SB3 learners, the actor
                                                    for phase-DDPG); replay it with
                                                    :func:`load_run_policy`, which applies the
                                                    run's action map (BGPS's residual)
``actions.json``   at the end                       the final policy's episode: ``actions``
                                                    (1000 x 2 applied joint velocities, rad/s)
                                                    and its ``return`` (ceiling warm start)
``metrics.json``   last, only when finished         see :func:`swimbench.rl.train.train`
=================  ===============================  ============================================

Every file is written atomically, so a folder with ``metrics.json`` is a finished run and a folder
with ``checkpoint/latest.json`` but no ``metrics.json`` is a partial run that ``--resume``
continues.
"""

from __future__ import annotations

from pathlib import Path

from swimbench import methods
from swimbench.gaits import FourierGait
from swimbench.io import read_json
from swimbench.rl.actions import UnitActions
from swimbench.rl.bgps import residual_actions
# the file names, defined in the core and read by the learners from here too
from swimbench.run_folder import (ACTIONS, BASELINE, CHECKPOINT_DIR, CONFIG, CURVE,
                                  CURVE_COLUMNS, LATEST, METRICS)
from swimbench.variants import Variant



def run_state(run_dir) -> str:
    """``"finished"`` (metrics.json exists), ``"partial"`` (a checkpoint, no metrics) or
    ``"new"``."""
    run_dir = Path(run_dir)
    if (run_dir / METRICS).is_file():
        return "finished"
    if (run_dir / CHECKPOINT_DIR / LATEST).is_file():
        return "partial"
    return "new"


def run_variant(config: dict) -> Variant:
    """The protocol variant a run was made under (its config's ``variant``; absent: the
    default protocol)."""
    return Variant.make(config.get("variant"))


def action_map(config: dict, run_dir):
    """The map from the SB3 box action to rad/s that a run used, by its method's ``action``
    (:mod:`swimbench.methods`), at the speed limit of the run's protocol variant: a = v_max u
    (``unit``); the residual (``residual``: BGPS, which reads the run's own copy of its baseline
    gait); ``None`` for a learner whose actor outputs the action itself (``own``)."""
    v_max = run_variant(config).v_max
    action = methods.get(config["method"]).action
    if action == "residual":
        return residual_actions(FourierGait.load(Path(run_dir) / BASELINE), config["action_range"],
                                v_max)
    if action == "own":
        return None
    return UnitActions(v_max)


def load_run_policy(run_dir):
    """The final policy of a finished training run, for ``swimbench evaluate RUN_DIR``.

    :return: (policy, swimmer, task): the policy has an SB3-style ``predict(obs)`` returning joint
        velocities in rad/s (and is callable obs -> action). It must be played under the run's
        protocol variant (:func:`run_variant` of its config.json; a normalised-input policy
        scales its inputs itself).
    :raises ValueError: if the folder is not a finished run.
    """
    run_dir = Path(run_dir)
    state = run_state(run_dir)
    if state != "finished":
        detail = ("it is a partial run; finish it with swimbench learn --resume --out "
                  f"{run_dir}" if state == "partial" else "no metrics.json")
        raise ValueError(f"{run_dir} is not a finished training run ({detail})")
    config = read_json(run_dir / CONFIG)
    method = methods.get(config["method"])
    policy_path = run_dir / method.policy_file
    if not policy_path.is_file():
        raise ValueError(f"{run_dir} is not a finished training run (no {policy_path.name})")
    policy = method.agent_class().replay(policy_path, action_map(config, run_dir), method)
    return policy, config["swimmer"], config["task"]

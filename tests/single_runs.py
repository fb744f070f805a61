"""Short single trials, trained by ``swimbench.rl.train.train``, and the record of what they gave
before a single trial became a population of one (issue 26, item 6).

``tests/data/single_runs.json`` was written by this module at commit f0821ac, where a lone PPO or
BGPS trial still trained through FastPPO's own rollout and update and a lone phase-DDPG trial
through PhaseDDPG's own learn loop: ``python tests/single_runs.py`` (one thread). Run again, it
overwrites the record with today's code's numbers. ``tests/test_rl_train.py`` trains the same
trials through today's path and compares every curve row, final return and final action
sequence to the bit, on a CPU of the model that made the record (float sums round differently on
another; ``docs/reproducibility.md``).

The trials cover what a population of one must hold: both PPO settings (the paper's, the RL
Zoo's with VecNormalize), BGPS's residual, widths other than the population's (1, 16 swimmers),
every PPO hyperparameter overridden at once (a minibatch that does not divide the rollout, no
advantage normalisation), domain randomisation, protocol variants, and phase-DDPG with its
hyperparameters, a perturbation and a variant.
"""

from __future__ import annotations

import csv
import hashlib
import json
import sys
import tempfile
from pathlib import Path

RECORD = Path(__file__).parent / "data" / "single_runs.json"

#: every PPO setting a trial may override, at once: a minibatch of 100 leaves a last one of 48
#: of the 2048 rows, each of the others differs from both PPO settings
PPO_OVERRIDES = {"learning_rate": 1e-3, "n_epochs": 3, "batch_size": 100, "gamma": 0.95,
                 "gae_lambda": 0.9, "clip_range": 0.1, "ent_coef": 0.01, "vf_coef": 0.3,
                 "max_grad_norm": 1.0}
#: phase-DDPG past its random-action warm-up within a few hundred steps
DDPG_QUICK = {"learning_starts": 400, "buffer_size": 8000, "batch_size": 64}
DR = {"start": 0.25, "action_noise": 0.25, "mismatch": 0.25, "shove": 0.25}

#: name -> LearnConfig keyword arguments
TRIALS = {
    "ppo": dict(method="ppo", swimmer="low", task="distance", seed=0, steps=4096,
                eval_every=2048),
    "bgps": dict(method="bgps", swimmer="low", task="energy", seed=1, action_range=0.3,
                 steps=4096, eval_every=2048),
    "bgps-tuned": dict(method="bgps-tuned", swimmer="high", task="distance", seed=2,
                       action_range=0.15, steps=8192, eval_every=4096),
    "ppo-1-swimmer-overrides": dict(method="ppo", swimmer="high", task="energy", seed=3,
                                    n_envs=1, hyperparams=PPO_OVERRIDES, steps=4096,
                                    eval_every=2048),
    "bgps-16-swimmers-raw-advantages": dict(method="bgps", swimmer="low", task="distance",
                                            seed=4, n_envs=16,
                                            hyperparams={"normalize_advantage": False},
                                            steps=4096, eval_every=2048),
    "bgps-dr": dict(method="bgps", swimmer="low", task="distance", seed=5, perturbation=DR,
                    steps=4096, eval_every=2048),
    "ppo-variant": dict(method="ppo", swimmer="high", task="distance", seed=6,
                        variant={"observation": "normalised", "alpha_max": 0.8}, steps=4096,
                        eval_every=2048),
    "ppo-tuned-2-swimmers-override": dict(method="ppo-tuned", swimmer="low", task="energy",
                                          seed=7, n_envs=2, hyperparams={"learning_rate": 3e-4},
                                          steps=8192, eval_every=4096),
    "phase-ddpg": dict(method="phase-ddpg", swimmer="low", task="distance", seed=8, n_envs=4,
                       hyperparams=DDPG_QUICK, steps=2400, eval_every=800),
    "phase-ddpg-dr": dict(method="phase-ddpg", swimmer="high", task="energy", seed=9, n_envs=4,
                          hyperparams=DDPG_QUICK, perturbation=DR, steps=2400, eval_every=1200),
    "phase-ddpg-variant": dict(method="phase-ddpg", swimmer="high", task="distance", seed=10,
                               n_envs=2, hyperparams=DDPG_QUICK,
                               variant={"link_density": 1.0, "alpha_max": 0.9}, steps=1600,
                               eval_every=800),
}


def outcome(run: Path) -> dict:
    """What a finished trial's folder says about its training: the curve without its wall times
    (each number as curve.csv writes it), the final return, and a digest of the final episode's
    actions (actions.json)."""
    with open(run / "curve.csv") as fh:
        curve = [[row["steps"], row["return"], row["distance_m"], row["penalty"]]
                 for row in csv.DictReader(fh)]
    record = json.loads((run / "actions.json").read_text())
    digest = hashlib.sha256(json.dumps(record["actions"]).encode()).hexdigest()
    metrics = json.loads((run / "metrics.json").read_text())
    return {"curve": curve, "final_return": metrics["final_return"], "actions_sha256": digest}


def train_trial(name: str, root: Path) -> dict:
    """Train trial ``name`` of :data:`TRIALS` alone in ``root / name`` and return its
    :func:`outcome`."""
    import torch

    from swimbench.rl.train import LearnConfig, train

    torch.set_num_threads(1)
    config = LearnConfig(**TRIALS[name], optimum_dir=str(root / "no-optimum"))
    train(config, root / name, progress=False)
    return outcome(root / name)


def main() -> None:
    import subprocess

    from swimbench.io import cpu_model

    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=Path(__file__).parent).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        trials = {}
        for name in TRIALS:
            trials[name] = train_trial(name, Path(tmp))
            print(f"{name}: final return {trials[name]['final_return']}", flush=True)
    RECORD.parent.mkdir(exist_ok=True)
    RECORD.write_text(json.dumps({"commit": commit, "cpu": cpu_model(),
                                  "command": "python tests/single_runs.py",
                                  "trials": trials}, indent=1) + "\n")
    print(f"wrote {RECORD}", file=sys.stderr)


if __name__ == "__main__":
    main()

"""Bad input, bad output paths and interrupted runs, as a hostile user meets them.

Every bad input of the table gets exit code 2 and exactly one line on stderr that names the culprit,
no traceback, and leaves no file behind (the README's reliability section lists the cases). Then
the behaviours around killed runs: workers die with their bench, a new bench waits for an old one's
workers, a trial cut off after its first checkpoint is resumed by the bench (not counted as
finished, not restarted), a damaged result file is named before any work, and a report of a
directory that a bench is still writing says it is partial.
"""

import fcntl
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from benchutil import bench_command, run_bench, write_config

from swimbench.bench import layout
from swimbench.bench.config import ConfigError, load_config
from swimbench.bench.runner import ResultsLock, open_results
from swimbench.cli import main
from swimbench.env import SwimmerEnv
from swimbench.gaits import FourierGait, bfg, check_playable
from swimbench.model import make_swimmer
from swimbench.protocol import ALPHA0
from swimbench.reports.markdown import markers
from swimbench.reports.results import load_results
from swimbench.optim import optimise_fourier
from swimbench.optim.problem import Settings
from swimbench.rl.actions import UnitActions
from swimbench.rl.phase_ddpg import PhaseDDPGArgs
from swimbench.rl.train import check_population
from swimbench.rl.ppo import ZOO, make_ppo, policy_kwargs
from swimbench.rl.train import LearnConfig, train
from swimbench.variants import Variant
from swimbench.vec_env import SwimmerVecEnv

#: a tiny grid: one PPO trial of two updates with a checkpoint after the first, no optimisation
TINY = dict(name="tiny", swimmers=["low"], tasks=["distance"], seeds=1, methods=["ppo"],
            optimise=dict(sweep=[], starts=1, ceiling=False, ceiling_from_policies=False),
            learn=dict(steps=4096, eval_every=2048, checkpoint_every=2048))


#: a valid robustness section on TINY (its one learner, PPO, is the grid's)
ROBUST = dict(perturbations=["shove"], levels=[0.5], episodes=2, first_seed=100, steps=10,
              controllers=["bfg"], mpc_horizon=3, learners=["ppo"], dr_level=0.25)
#: file stem -> (changes to ROBUST, what the error line must name); None removes the key
BAD_ROBUSTNESS = {
    "rob-unknown-key": (dict(horizon=5), "'robustness.horizon'"),
    "rob-missing-key": (dict(dr_level=None), "robustness.dr_level"),
    "rob-perturbation": (dict(perturbations=["wind"]), "'wind'"),
    "rob-level-zero": (dict(levels=[0.0, 0.5]), "robustness.levels"),
    "rob-level-above-one": (dict(levels=[1.5]), "robustness.levels"),
    "rob-no-episodes": (dict(episodes=0), "robustness.episodes"),
    "rob-seeds-overlap": (dict(first_seed=0), "training seed"),
    "rob-negative-seed": (dict(first_seed=-1), "robustness.first_seed"),
    "rob-long-episode": (dict(steps=5000), "robustness.steps"),
    "rob-controller": (dict(controllers=["pid"]), "'pid'"),
    "rob-horizon": (dict(controllers=["mpc"], mpc_horizon=0), "robustness.mpc_horizon"),
    "rob-learner-not-in-grid": (dict(learners=["bgps:0.3"]), "'bgps:0.3'"),
    "rob-dr-level-zero": (dict(dr_level=0), "robustness.dr_level"),
    "rob-nothing": (dict(controllers=[], learners=[]), "nothing to evaluate"),
}


def _gait(c0, a, b=None, omega=1.0) -> FourierGait:
    a = np.asarray(a, dtype=float)
    return FourierGait(c0=c0, a=a, b=np.zeros_like(a) if b is None else b, omega=omega)


@pytest.fixture
def inputs(tmp_path, monkeypatch):
    """A working folder of bad inputs; the commands run in it."""
    monkeypatch.chdir(tmp_path)
    p = tmp_path
    # starts at alpha0, then swings 60 rad: beyond the joint limit
    _gait([ALPHA0[0] - 60, ALPHA0[1]], [[60.0], [0.0]]).save(p / "big-gait.json")
    # within the joint box, but at 3 rad/s: beyond the speed limit
    _gait([ALPHA0[0] - 0.3, ALPHA0[1]], [[0.3], [0.0]], omega=10.0).save(p / "fast-gait.json")
    # BFG with an offset: alpha(0) is not alpha0
    g = bfg()
    FourierGait(c0=[0.2, 0.0], a=g.a, b=g.b, omega=g.omega).save(p / "offset-gait.json")
    _gait([0.0, 0.0, 0.0], [[0.1], [0.1], [0.1]]).save(p / "three-joint.json")
    (p / "corrupt.json").write_text('{"type": "fourier", "omega": ')
    # hand-written gait files: a trailing comma, a misspelt key, rows of unequal length
    (p / "trailing.json").write_text('{"type": "fourier", "omega": 1, "a": [[0.6], [0.3]], '
                                     '"b": [[0], [0]],}')
    (p / "misspelt.json").write_text('{"type": "fourier", "omega": 1, "c_0": [0, 0], '
                                     '"a": [[0.6], [0.3]], "b": [[0], [0]]}')
    (p / "ragged.json").write_text('{"type": "fourier", "omega": 1, "a": [[0.6, 0.1], [0.3]], '
                                   '"b": [[0, 0], [0]]}')
    (p / "learn-bad.toml").write_text('methd = "ppo"\n')
    # a finished 2048-step PPO run as the bench leaves them: no final checkpoint kept (its
    # record alone: what an extension reads before it refuses)
    (p / "finished-run").mkdir()
    (p / "finished-run" / "config.json").write_text(json.dumps(
        LearnConfig("ppo", "low", "distance", steps=2048, eval_every=2048).resolved()))
    (p / "finished-run" / "metrics.json").write_text("{}")
    # a result file that records the problem it was made for
    (p / "high-energy-result.json").write_text(json.dumps(
        {"swimmer": "high", "task": "energy", "gait": bfg().to_dict()}))
    (p / "afile").write_text("a file, not a folder\n")
    (p / "page.md").write_text("# a page without a generated block\n")
    start, end = markers("animation")
    (p / "anim.md").write_text(f"# a page with the block\n{start}\n{end}\n")
    # an optimiser's result made under other settings, where a run would write its own
    (p / "opt").mkdir()
    (p / "opt" / "fourier-low-distance-h1.json").write_text(json.dumps(
        {"kind": "fourier", "swimmer": "low", "task": "distance", "harmonics": 1,
         "settings": {"alpha_max": 0.9}, "gait": bfg().to_dict()}))
    (p / "adir").mkdir()
    (p / "adir.png").mkdir()
    (p / "empty.toml").write_text("")
    (p / "truncated.toml").write_text('name = "cut"\nswimmers = ["low"]\ntasks = ["distance"]\n'
                                      'seeds = 1\n')
    (p / "bad-extends.toml").write_text('extends = "no-such-base.toml"\n')
    write_config(p / "tiny.toml", **TINY)
    for stem, (changes, _) in BAD_ROBUSTNESS.items():
        section = {k: v for k, v in {**ROBUST, **changes}.items() if v is not None}
        write_config(p / f"{stem}.toml", **TINY, robustness=section)
    write_config(p / "rob-bgps-range.toml", **{**TINY, "methods": ["bgps"]},
                 robustness={**ROBUST, "learners": ["bgps:0.25"]})
    write_config(p / "rob-ppo-range.toml", **TINY, robustness={**ROBUST, "learners": ["ppo:0.3"]})
    for name, sensitivity in BAD_SENSITIVITY.items():
        if isinstance(sensitivity, str):  # as written, for what write_config cannot write: a
            tiny = (p / "tiny.toml").read_text()  # top-level key first, a table last
            text = tiny + sensitivity if sensitivity.startswith("\n[") else sensitivity + tiny
            (p / f"{name}.toml").write_text(text)
        else:
            write_config(p / f"{name}.toml", **{**TINY, **sensitivity})
    # a finished-looking run folder whose config names an impossible protocol variant
    bad_run = p / "bad-variant-run"
    bad_run.mkdir()
    (bad_run / "metrics.json").write_text("{}")
    (bad_run / "policy.zip").write_text("")
    (bad_run / "config.json").write_text(json.dumps(
        {"method": "ppo", "swimmer": "low", "task": "distance", "variant": {"v_max": -1}}))
    # the tiny grid's results directory, and a config that differs in more than its methods
    open_results(load_config(p / "tiny.toml"), p / "tinyresults")
    write_config(p / "tiny-longer.toml", **{**TINY, "methods": ["ppo", "sac"],
                                            "learn": {**TINY["learn"], "steps": 8192}})
    # a results directory whose one finished trial has a damaged metrics.json
    res = p / "damaged"
    open_results(load_config(p / "tiny.toml"), res)
    run = layout.run_dir(res, "low", "distance", "ppo", 0)
    run.mkdir(parents=True)
    (run / "metrics.json").write_text("{not json")
    (p / "notresults").mkdir()
    # the seeding rule's settings, and a results directory whose seeds file names no cell of it
    write_config(p / "seeding-cap.toml", **TINY, seeding={"max_seeds": 11})
    write_config(p / "seeding-step.toml", **TINY, seeding={"step": 0})
    write_config(p / "cell-seeds-gait.toml", **{**TINY, "methods": ["bfg", "ppo"], "learn": {
        **TINY["learn"], "cell_seeds": {"low-distance bfg": 3}}})
    open_results(load_config(p / "tiny.toml"), p / "badseeds")
    (p / "badseeds" / layout.SEEDS_FILE).write_text('{"cells": {"low-distance sac": 4}}')
    return p


#: bad [sensitivity] sections of a tiny config (one low-Re distance PPO cell): name -> the
#: config's changes, or text added to it as written
BAD_SENSITIVITY = {
    "sens-not-table": "sensitivity = 3\n",
    "sens-unknown-key": {"sensitivity": {"variant": {"a": {"v_max": 1.8}}}},
    "sens-method": {"sensitivity": {"methods": ["bfg"], "variants": {"a": {"v_max": 1.8}}}},
    "sens-range": {"sensitivity": {"action_ranges": [0.5], "variants": {"a": {"v_max": 1.8}}}},
    "sens-ceiling": {"sensitivity": {"ceiling": "yes", "variants": {"a": {"v_max": 1.8}}}},
    "sens-no-variants": {"sensitivity": {"methods": ["ppo"]}},
    "sens-empty-variants": "\n[sensitivity.variants]\n",
    "sens-bad-name": {"sensitivity": {"variants": {"bad/name": {"v_max": 1.8}}}},
    "sens-dotted-name": "\n[sensitivity.variants]\njoint-0.8 = { alpha_max = 0.8 }\n",
    "sens-not-a-table": {"sensitivity": {"variants": {"a": 0.8}}},
    "sens-unknown-field": {"sensitivity": {"variants": {"a": {"alpha": 0.8}}}},
    "sens-joint-limit": {"sensitivity": {"variants": {"a": {"alpha_max": 0.5}}}},
    "sens-joint-limit-text": {"sensitivity": {"variants": {"a": {"alpha_max": "wide"}}}},
    "sens-speed-limit": {"sensitivity": {"variants": {"a": {"v_max": 0.3}}}},
    "sens-density": {"sensitivity": {"variants": {"a": {"link_density": -1.0}}}},
    "sens-observation": {"sensitivity": {"variants": {"a": {"observation": "scaled"}}}},
    "sens-penalty": {"sensitivity": {"variants": {"a": {"penalty": "cube"}}}},
    "sens-default": {"sensitivity": {"variants": {"a": {"alpha_max": 1.0}}}},
    "sens-twins": {"sensitivity": {"variants": {"a": {"v_max": 1.8}, "b": {"v_max": 1.8}}}},
    "sens-idle": {"sensitivity": {"variants": {"a": {"link_density": 1.0}}}},
    "sens-own-inputs": {"methods": ["bfg", "phase-ddpg", "ppo-tuned"],
                        "sensitivity": {"variants": {"a": {"observation": "normalised"}}}},
}

#: (arguments, what the error line must name)
CASES = {
    "evaluate: missing gait file": (["evaluate", "missing.json"], "missing.json"),
    "evaluate: gait beyond the joint limit": (["evaluate", "big-gait.json"], "joint limit"),
    "evaluate: gait beyond the speed limit": (["evaluate", "fast-gait.json"], "speed limit"),
    "evaluate: gait not starting at alpha0": (["evaluate", "offset-gait.json"], "alpha0"),
    # three joints are a four-link swimmer's, and this gait does not start at its alpha0
    "evaluate: gait with three joints": (["evaluate", "three-joint.json"],
                                         "every episode of the 4-link swimmer starts at"),
    "evaluate: gait with three joints on three links": (
        ["evaluate", "three-joint.json", "--links", "3"], "is for a 4-link swimmer"),
    "evaluate: corrupt gait file": (["evaluate", "corrupt.json"], "corrupt.json"),
    "evaluate: unknown swimmer": (["evaluate", "bfg", "--swimmer", "medium"], "--swimmer"),
    "evaluate: --json under a file": (["evaluate", "bfg", "--json", "afile/out.json"], "afile"),
    "evaluate: --json onto a folder": (["evaluate", "bfg", "--json", "adir"], "is a folder"),
    "plot: no image suffix": (["plot", "curvature", "-o", "noext"], "ending in"),
    "plot: -o under a file": (["plot", "curvature", "-o", "afile/x.png"], "afile"),
    "plot: -o onto a folder": (["plot", "curvature", "-o", "adir.png"], "is a folder"),
    "plot: dpi too large": (["plot", "curvature", "-o", "x.png", "--dpi", "1e9"], "--dpi"),
    "plot: joint limit too large": (["plot", "curvature", "-o", "x.png", "--alpha-max", "100"],
                                    "--alpha-max"),
    "plot: unknown map": (["plot", "spiral", "-o", "x.png"], "spiral"),
    "optimise: harmonics too large": (["optimise", "--harmonics", "1000000000"], "--harmonics"),
    "optimise: no starts": (["optimise", "--starts", "0"], "--starts"),
    "optimise: negative seed": (["optimise", "--seed", "-1"], "--seed"),
    "optimise: too many jobs": (["optimise", "--jobs", "100000"], "--jobs"),
    "optimise: no iterations": (["optimise", "--max-iter", "0"], "--max-iter"),
    "optimise: zero speed limit": (["optimise", "--v-max", "0"], "--v-max"),
    "optimise: --out is a file": (["optimise", "--out", "afile"], "afile"),
    "optimise: --out under a file": (["optimise", "--out", "afile/sub"], "afile"),
    "optimise: corrupt warm start": (["optimise", "--ceiling", "--warm-start", "corrupt.json"],
                                     "corrupt.json"),
    "learn: unknown method": (["learn", "--method", "ddpg"], "ddpg"),
    "learn: tuned PPO with a width not dividing its update": (
        ["learn", "--method", "ppo-tuned", "--n-envs", "3"], "must divide 4096"),
    "learn: SAC with several swimmers": (["learn", "--method", "sac", "--n-envs", "2"],
                                         "steps one swimmer"),
    "learn: TD3 with a BGPS action range": (
        ["learn", "--method", "td3", "--action-range", "0.2"], "--action-range"),
    "learn: steps without bound": (["learn", "--method", "ppo", "--steps", "1e30"], "--steps"),
    "learn: action range beyond 0.6": (["learn", "--method", "bgps", "--action-range", "10"],
                                       "--action-range"),
    "learn: baseline beyond the joint limit": (
        ["learn", "--method", "bgps", "--baseline", "big-gait.json"], "joint limit"),
    # three joints are a four-link swimmer's (its count when --links is left out), and this gait
    # does not start at its alpha0
    "learn: baseline with three joints": (
        ["learn", "--method", "bgps", "--baseline", "three-joint.json"],
        "every episode of the 4-link swimmer starts at"),
    "learn: baseline with three joints on three links": (
        ["learn", "--method", "bgps", "--baseline", "three-joint.json", "--links", "3"],
        "3 joints"),
    "learn: --out is a file": (["learn", "--method", "ppo", "--out", "afile"], "afile"),
    "learn: negative seed": (["learn", "--method", "ppo", "--seed", "-3"], "--seed"),
    "learn: too many swimmers": (["learn", "--method", "ppo", "--n-envs", "100000"], "--n-envs"),
    "learn: zero eval interval": (["learn", "--method", "ppo", "--eval-every", "0"],
                                  "--eval-every"),
    "bench: empty config": (["bench", "empty.toml", "--dry-run"], "missing key 'name'"),
    "bench: truncated config": (["bench", "truncated.toml", "--dry-run"], "missing key 'methods'"),
    "bench: missing config": (["bench", "missing.toml"], "missing.toml"),
    "bench: extends a missing file": (["bench", "bad-extends.toml"], "no-such-base.toml"),
    "bench: --out is a file": (["bench", "tiny.toml", "--out", "afile", "--dry-run"], "afile"),
    "bench: no workers": (["bench", "tiny.toml", "--workers", "0"], "--workers"),
    "bench: damaged finished trial": (["bench", "tiny.toml", "--out", "damaged", "--dry-run"],
                                      "metrics.json"),
    **{f"bench: robustness {stem[4:]}": (["bench", f"{stem}.toml", "--dry-run"], culprit)
       for stem, (_, culprit) in BAD_ROBUSTNESS.items()},
    "bench: robustness BGPS range not in the grid": (
        ["bench", "rob-bgps-range.toml", "--dry-run"], "'bgps:0.25'"),
    "bench: robustness PPO with a range": (["bench", "rob-ppo-range.toml", "--dry-run"],
                                           "'ppo:0.3'"),
    **{f"bench: [sensitivity] {what}": (["bench", f"{name}.toml", "--dry-run"], culprit)
       for name, what, culprit in (
           ("sens-not-table", "not a table", "sensitivity: must be a table"),
           ("sens-unknown-key", "unknown key", "'sensitivity.variant'"),
           ("sens-method", "method not in methods", "sensitivity.methods: 'bfg'"),
           ("sens-range", "range not in learn", "sensitivity.action_ranges: 0.5"),
           ("sens-ceiling", "ceiling not a boolean", "sensitivity.ceiling"),
           ("sens-no-variants", "no variants", "sensitivity.variants: must be a table"),
           ("sens-empty-variants", "empty variants", "sensitivity.variants: must be a table"),
           ("sens-bad-name", "name not a folder name", "sensitivity.variants.bad/name"),
           ("sens-dotted-name", "unquoted dotted name", "quote a name with a dot"),
           ("sens-not-a-table", "variant not a table", "table of settings"),
           ("sens-unknown-field", "unknown setting", "unknown protocol setting 'alpha'"),
           ("sens-joint-limit", "joint limit inside alpha0", "alpha_max must exceed"),
           ("sens-joint-limit-text", "joint limit not a number", "alpha_max must be a positive"),
           ("sens-speed-limit", "BFG beyond the speed limit", "beyond the speed limit 0.3"),
           ("sens-density", "negative link density", "link_density must be a positive"),
           ("sens-observation", "unknown observation", "unknown observation 'scaled'"),
           ("sens-penalty", "unknown penalty", "unknown penalty 'cube'"),
           ("sens-default", "the default protocol", "is the default protocol"),
           ("sens-twins", "two names for one variant", "same protocol as variant 'a'"),
           ("sens-idle", "a variant that changes nothing", "changes nothing in this grid"),
           ("sens-own-inputs", "normalised inputs for learners with their own",
            "sensitivity.variants.a: changes nothing"))},
    "evaluate: run folder with a bad variant": (["evaluate", "bad-variant-run"], "v_max"),
    "bench: extending a results folder with other budgets": (
        ["bench", "tiny-longer.toml", "--out", "tinyresults", "--dry-run"], "learn.steps"),
    "bench: [seeding] above the cap of 10": (["bench", "seeding-cap.toml", "--dry-run"],
                                            "seeding.max_seeds: must be an integer from 2 to 10"),
    "bench: [seeding] step of 0": (["bench", "seeding-step.toml", "--dry-run"], "seeding.step"),
    "bench: learn.cell_seeds naming a gait": (["bench", "cell-seeds-gait.toml", "--dry-run"],
                                              "'low-distance bfg' is not a learning cell"),
    "bench: a seeds file naming a cell the grid has not": (
        ["bench", "tiny.toml", "--out", "badseeds", "--dry-run"],
        "seeds.json: 'low-distance sac' is not a learning cell"),
    "report: missing folder": (["report", "missing-dir"], "missing-dir"),
    "report: not a results folder": (["report", "notresults"], "bench.json"),
    "report: output not a PDF": (["report", "damaged", "-o", "x.png"], "ending in .pdf"),
    "report: -o under a file": (["report", "damaged", "-o", "afile/r.pdf"], "afile"),
    "report: damaged result file": (["report", "damaged", "-o", "r.pdf"], "metrics.json"),
    "report: --animation-image without --animation": (
        ["report", "damaged", "--no-pdf", "--markdown", "r.md", "--animation-image", "x.gif"],
        "--animation-image x.gif: needs --animation"),
    "report: --animation without its image": (
        ["report", "damaged", "--no-pdf", "--animation", "page.md"], "give --animation-image"),
    "report: --animation into a page without its block": (
        ["report", "damaged", "--no-pdf", "--animation", "page.md", "--animation-image", "x.gif"],
        "page.md: no generated block 'animation'"),
    "report: --animation on a folder without its targets": (
        ["report", "tinyresults", "--no-pdf", "--animation", "anim.md", "--animation-image",
         "x.gif"], "--animation: tinyresults lacks one of its targets"),
    "report: --animation-image not a GIF": (
        ["report", "damaged", "--no-pdf", "--animation", "page.md", "--animation-image", "x.png"],
        "ending in .gif"),
    "animate: output not a GIF": (["animate", "bfg", "-o", "swim.mp4"], "ending in .gif"),
    "animate: labels do not match the targets": (
        ["animate", "bfg", "bfg", "--labels", "one", "-o", "x.gif"], "--labels: 1 label(s) for 2"),
    "animate: gait beyond the joint limit": (["animate", "big-gait.json", "-o", "x.gif"],
                                             "joint limit"),
    "mpc: no horizon": (["mpc", "--horizon", "0"], "--horizon"),
    "mpc: gait beyond the joint limit": (["mpc", "--gait", "big-gait.json"], "joint limit"),
    "no such command": (["nosuch"], "nosuch"),
    "evaluate: hand-written gait with a trailing comma": (
        ["evaluate", "trailing.json"], "trailing.json: not valid JSON: Expecting property name"),
    "evaluate: hand-written gait with a misspelt key": (["evaluate", "misspelt.json"],
                                                        "unknown key 'c_0'"),
    "evaluate: hand-written gait with ragged rows": (["evaluate", "ragged.json"],
                                                     "one list of N numbers per joint"),
    "evaluate: a result file on another problem than the flag's": (
        ["evaluate", "high-energy-result.json", "--swimmer", "low"], "made for high Re energy"),
    "learn: --steps below one evaluation interval": (
        ["learn", "--method", "bgps", "--steps", "4096"],
        "--steps 4,096 is below one evaluation interval (--eval-every 25,000)"),
    "gait: beyond the joint limit": (
        ["gait", "--amplitude", "0.9", "0.9", "--phase", "0", "3", "-o", "g.json"], "joint limit"),
    "gait: output not JSON": (["gait", "--amplitude", "0.6", "0.6", "-o", "g.txt"],
                              "ending in .json"),
    "learn: an unknown hyperparameter": (["learn", "--method", "ppo", "--hyperparams", "lr=3"],
                                         "ppo has no hyperparameter 'lr'"),
    "learn: a hyperparameter of the wrong type": (
        ["learn", "--method", "ars", "--hyperparams", "n_delta=2.5"], "n_delta of ars must be"),
    "learn: a hyperparameter not KEY=VALUE": (["learn", "--method", "ppo", "--hyperparams", "x"],
                                              "is not KEY=VALUE"),
    "learn: a config file with an unknown key": (["learn", "--config", "learn-bad.toml"],
                                                 "unknown key 'methd'"),
    "learn: a missing config file": (["learn", "--config", "none.toml"], "none.toml"),
    "learn: no method anywhere": (["learn", "--steps", "5000"], "--method"),
    "plot: curves without a run": (["plot", "curves", "-o", "c.png"], "one or more run folders"),
    "evaluate: a protocol under which BFG crosses the speed limit": (
        ["evaluate", "bfg", "--protocol", "v_max=0.5"], "beyond the speed limit 0.5"),
    "evaluate: a protocol other than the file's record": (
        ["evaluate", "high-energy-result.json", "--protocol", "v_max=1.8"],
        "was made under the default protocol"),
    "evaluate: an unknown protocol setting": (["evaluate", "bfg", "--protocol", "alpha=0.8"],
                                              "unknown protocol setting 'alpha'"),
    "evaluate: a drag ratio below zero": (["evaluate", "bfg", "--protocol", "drag_ratio=-1"],
                                          "drag_ratio must be a positive number"),
    "optimise: a joint limit given twice": (
        ["optimise", "--alpha-max", "0.9", "--protocol", "alpha_max=0.8"],
        "--alpha-max and --protocol alpha_max=... both given"),
    "optimise: a setting of the learners only": (
        ["optimise", "--protocol", "observation=normalised"], "the optimiser has no use for it"),
    "optimise: a result of other settings where it would write": (
        ["optimise", "--harmonics", "1", "--swimmer", "low", "--task", "distance", "-o", "opt"],
        "fourier-low-distance-h1.json was made under other settings"),
    "learn: extending a run that kept no checkpoint": (
        ["learn", "--method", "ppo", "--resume", "--steps", "8192", "-o", "finished-run"],
        "kept no final checkpoint"),
    "plot: curves of a folder that is no run": (["plot", "curves", "adir", "-o", "c.png"],
                                                "adir: not a training run folder"),
}


def _files(folder: Path) -> set[Path]:
    """Every file under ``folder`` but the bench's lock files (empty, and never taken for
    results)."""
    locks = {layout.LOCK_FILE, layout.WORKERS_LOCK_FILE}
    return {p for p in folder.rglob("*") if p.is_file() and p.name not in locks}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_is_one_line_exit_2_and_leaves_nothing(case, inputs, capsys):
    argv, culprit = CASES[case]
    before = _files(inputs)
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2, (case, out, err)
    assert err.count("\n") == 1 and err.startswith("swimbench: error: "), err
    assert culprit in err, err
    assert "Traceback" not in err + out
    assert _files(inputs) == before, "a bad input left files behind"


def test_the_table_covers_every_subcommand():
    commands = {argv[0] for argv, _ in CASES.values() if argv}
    assert commands >= {"evaluate", "plot", "optimise", "learn", "bench", "report"}
    assert len(CASES) >= 40


@pytest.mark.parametrize("case", ["learn: steps without bound", "bench: empty config",
                                  "evaluate: gait beyond the joint limit"])
def test_a_real_process_prints_the_same_one_line(case, inputs):
    argv, culprit = CASES[case]
    proc = subprocess.run([sys.executable, "-m", "swimbench.cli", *argv], capture_output=True,
                          text=True, cwd=inputs)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and culprit in proc.stderr
    assert "Traceback" not in proc.stderr


#: Python API calls with bad input: (call, what the ValueError must name)
API_CASES = {
    "env step with three joint velocities": (lambda p: SwimmerEnv().step(np.zeros(3)), "(3,)"),
    "unknown fluid": (lambda p: make_swimmer("medium"), "medium"),
    "vector env with no steps": (lambda p: SwimmerVecEnv(2, max_steps=0), "max_steps"),
    "vector env starting outside the joint box": (
        lambda p: SwimmerVecEnv(2, alpha0=(1.5, 0.0)), "joint limit"),
    "env with a negative energy weight": (lambda p: SwimmerEnv(beta=-1.0), "beta"),
    "corrupt gait file": (lambda p: FourierGait.load(p / "corrupt.json"), "corrupt.json"),
    "gait not starting at alpha0": (
        lambda p: check_playable(FourierGait.load(p / "offset-gait.json"), "offset-gait.json"),
        "alpha0"),
    "empty config file": (lambda p: load_config(p / "empty.toml"), "empty.toml"),
    "BGPS baseline beyond the joint limit": (
        lambda p: LearnConfig("bgps", "low", "distance", baseline=str(p / "big-gait.json")),
        "joint limit"),
    "learning budget of zero": (lambda p: LearnConfig("ppo", "low", "distance", steps=0),
                                "steps"),
    "variant inside the start shape": (lambda p: Variant(alpha_max=0.5), "alpha_max"),
    "variant with an unknown setting": (lambda p: Variant.make({"alpha": 1.0}), "'alpha'"),
    "variant with an unknown penalty": (lambda p: Variant(penalty="cube"), "cube"),
    "variant with a text speed limit": (lambda p: Variant(v_max="fast"), "v_max"),
    "env with an unknown penalty": (lambda p: SwimmerEnv(penalty="cube"), "penalty"),
    "vector env with an unknown penalty": (lambda p: SwimmerVecEnv(2, penalty="cube"),
                                           "penalty"),
    "optimiser settings with an unknown penalty": (lambda p: Settings(penalty="cube"),
                                                   "penalty"),
    "optimiser given limits twice": (
        lambda p: optimise_fourier(alpha_max=0.9, variant={"v_max": 1.8}), "either"),
    "learner with a bad variant": (
        lambda p: LearnConfig("ppo", "low", "distance", variant={"v_max": 0}), "v_max"),
    "BGPS on BFG beyond a variant's speed limit": (
        lambda p: LearnConfig("bgps", "low", "distance", variant={"v_max": 0.3}),
        "speed limit 0.3"),
    "phase-DDPG with normalised observations": (
        lambda p: LearnConfig("phase-ddpg", "low", "distance",
                              variant={"observation": "normalised"}), "phase-DDPG"),
    "tuned BGPS with normalised observations": (
        lambda p: LearnConfig("bgps-tuned", "low", "distance",
                              variant={"observation": "normalised"}), "VecNormalize"),
    "tuned PPO model with a variant's input scaling": (
        lambda p: make_ppo(SwimmerVecEnv(4), UnitActions(), 0, ZOO, "normalised"),
        "VecNormalize"),
    "population of two protocols": (
        lambda p: check_population([LearnConfig("ppo", "low", "distance"),
                                    LearnConfig("ppo", "low", "distance", seed=1,
                                                variant={"v_max": 1.8})], [p / "a", p / "b"]),
        "one protocol variant"),
    "PPO inputs of an unknown kind": (
        lambda p: policy_kwargs(SwimmerVecEnv(2), "scaled"), "scaled"),
}


@pytest.mark.parametrize("case", list(API_CASES))
def test_python_api_bad_input_is_a_one_line_value_error(case, inputs):
    call, culprit = API_CASES[case]
    with pytest.raises(ValueError) as err:
        call(inputs)
    message = str(err.value)
    assert "\n" not in message and culprit in message, message
    if "config" in case:
        assert isinstance(err.value, ConfigError)


def test_phase_ddpg_default_period_is_the_bfg_period():
    """The phase of phase-DDPG's networks runs at the baseline gait's period, 2 pi s."""
    assert PhaseDDPGArgs().period == pytest.approx(bfg().period)
    assert bfg().period == pytest.approx(2 * math.pi)


# -- interrupted runs --------------------------------------------------------------------------

def test_bench_resumes_a_trial_cut_off_after_its_first_checkpoint(tmp_path):
    """A run folder with a checkpoint and no metrics.json is unfinished: the bench resumes it from
    the checkpoint (its curve up to there is kept as written) and finishes it."""
    config = write_config(tmp_path / "tiny.toml", **TINY)
    out = tmp_path / "results"
    run = layout.run_dir(out, "low", "distance", "ppo", 0)
    learn = LearnConfig("ppo", "low", "distance", steps=4096, eval_every=2048,
                        checkpoint_every=2048, optimum_dir=str(out / "optimise"))
    from swimbench.rl.population import PPOPopulation  # a lone trial: a population of one

    original = PPOPopulation.learn_update
    calls = []

    def learn_then_die(self):
        if calls:  # the second update, after the checkpoint at 2048 steps
            raise KeyboardInterrupt
        calls.append(1)
        original(self)

    PPOPopulation.learn_update = learn_then_die
    try:
        with pytest.raises(KeyboardInterrupt):
            train(learn, run, progress=False)
    finally:
        PPOPopulation.learn_update = original
    assert (run / "checkpoint" / "latest.json").is_file() and not (run / "metrics.json").exists()
    partial = (run / "curve.csv").read_text().splitlines()
    proc = run_bench(config, out, "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    assert "learn 1 (0 done)" in proc.stdout
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["steps"] == 4096
    curve = (run / "curve.csv").read_text().splitlines()
    assert curve[:len(partial)] == partial  # resumed: the rows before the cut are untouched
    assert len(curve) == len(partial) + 1


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (dead, waiting to be reaped)."""
    try:
        return "State:\tZ" not in Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False


def _children(pid: int) -> list[int]:
    kids = []
    for status in Path("/proc").glob("[0-9]*/status"):
        try:
            text = status.read_text()
        except OSError:
            continue
        if f"\nPPid:\t{pid}\n" in text:
            kids.append(int(status.parent.name))
    return kids


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_killed_bench_takes_its_workers_with_it_and_a_rerun_finishes(tmp_path):
    config = write_config(tmp_path / "tiny.toml", **{**TINY, "learn": dict(
        steps=40_960, eval_every=2048, checkpoint_every=2048)})
    out = tmp_path / "results"
    proc = subprocess.Popen(bench_command(config, out, "--workers", "1"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    curve = layout.run_dir(out, "low", "distance", "ppo", 0) / "curve.csv"
    deadline = time.monotonic() + 120
    while not curve.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert curve.exists(), "the trial never started"
    workers = [p for p in _children(proc.pid) if p != proc.pid]
    assert workers
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    def alive():
        return [w for w in workers if _running(w)]

    gone_by = time.monotonic() + 0.3  # the kernel kills them at once; a polling thread took ~1 s
    while time.monotonic() < gone_by and alive():
        time.sleep(0.01)
    assert not alive(), "a worker outlived its bench by more than 0.3 s"
    again = run_bench(config, out, "--workers", "1")
    assert again.returncode == 0, again.stderr
    assert json.loads((curve.parent / "metrics.json").read_text())["steps"] == 40_960


def test_a_new_bench_waits_for_the_workers_of_an_old_one(tmp_path, monkeypatch):
    """While a worker holds the workers lock, no bench may take the results directory."""
    from swimbench.bench import runner

    monkeypatch.setattr(runner, "WORKER_GRACE_S", 0.2)
    with open(tmp_path / layout.WORKERS_LOCK_FILE, "a") as worker:
        fcntl.flock(worker, fcntl.LOCK_SH)
        with pytest.raises(ValueError, match="still running"):
            with ResultsLock(tmp_path):
                pass
    with ResultsLock(tmp_path):  # the worker is gone: the lock is free
        assert layout.bench_running(tmp_path)
    assert not layout.bench_running(tmp_path)


def test_a_report_of_a_running_bench_says_it_is_partial(inputs):
    from swimbench.reports.report import page_summary

    results = inputs / "notresults"
    open_results(load_config(inputs / "tiny.toml"), results)
    assert not load_results(results).running
    with ResultsLock(results):
        res = load_results(results)
        assert res.running
        texts = [t.get_text() for t in page_summary(res, []).texts]
        assert any(t.startswith("PARTIAL") for t in texts)

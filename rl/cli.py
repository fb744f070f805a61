"""``swimbench learn``: train one learner of the registry (:mod:`swimbench.methods`: PPO, BGPS,
phase-DDPG, the fair fight's library learners, or a plug-in's) on one swimmer and task (see
swimbench.cli)."""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import tomllib
from dataclasses import fields
from pathlib import Path

from swimbench import methods
from swimbench.arguments import (MAX_N_ENVS, UsageError, add_problem_arguments,
                                 add_protocol_argument, integer_in, key_value,
                                 number_in, output_dir, seed_int, step_count)
from swimbench.io import read_json
from swimbench.run_folder import CONFIG
from swimbench.perturbations import Perturbation
from swimbench.gaits import BFG_NAME, FourierGait
from swimbench.protocol import LEARN_STEPS, LINK_COUNTS, LINKS, MAX_ACTION_RANGE

PERTURBATIONS = tuple(f.name for f in fields(Perturbation))

#: Trials one ``--population-size`` may batch (the paper grid's largest swimmer x task cell is 55).
MAX_POPULATION = 1024

DESCRIPTION = """\
Train one method on one problem and write a run folder: curve.csv (one deterministic evaluation
episode every --eval-every steps, and one of the untrained policy at step 0), checkpoints, and at
the end the policy, actions.json (the final policy's 1000 applied actions, rad/s) and
metrics.json (final and best return, ratios to BFG and to the 3-harmonic Fourier optimum when
one exists, steps/s, configuration, versions). Defaults follow Hu & Dear: 2.5 M steps; PPO at the
PPO paper's MuJoCo settings (SB3's defaults), two hidden layers of 64 with ReLU, separate policy
and value networks. The library learners are Stable-Baselines3's (and sb3-contrib's) at the RL
Baselines3 Zoo's settings for Gymnasium's Swimmer (see the README's learners table)."""


def add_parser(subparsers) -> None:
    """Register ``learn``."""
    p = subparsers.add_parser("learn", help="train a learner (PPO, BGPS, phase-DDPG, SAC, ...) on "
                                            "a swimmer and task", description=DESCRIPTION)
    p.add_argument("--method", default=None, metavar="{" + ",".join(methods.learners()) + "}",
                   help="a learner of the registry: "
                        + "; ".join(f"{m.id}: {m.description}" for m in methods.all_methods()
                                    if m.id in methods.learners()))
    add_problem_arguments(p)
    p.add_argument("--links", type=integer_in(LINK_COUNTS[0], LINK_COUNTS[-1]), default=None,
                   metavar="N",
                   help=f"links of the swimmer, {LINK_COUNTS[0]} to {LINK_COUNTS[-1]}: the "
                        f"networks see the N - 1 joint angles, theta and t and act on N - 1 "
                        f"joint velocities; a residual method's baseline is the N-link one "
                        f"(bfg: the serpenoid; a gait file must have N - 1 joints) (default: "
                        f"the run folder's own with --resume, else the baseline file's, else "
                        f"{LINKS})")
    p.add_argument("--steps", type=step_count, default=None,
                   help="swimmer-steps of training, at most 1e9 (default: 2.5e6, the paper's)")
    p.add_argument("--seed", type=seed_int, nargs="+", default=None, metavar="SEED",
                   help="random seed, 0 to 2^32 - 1; several train one trial each (default: 0)")
    p.add_argument("--action-range", type=number_in(0, MAX_ACTION_RANGE), nargs="+",
                   default=None, metavar="R",
                   help="BGPS (and bgps-tuned) only: the residual's bound r in rad/s, "
                        "0 < r <= 0.6, |pi_RL| <= r; the paper ran 0.6, 0.3, 0.2, 0.15 and 0.1, "
                        "one per run; several train one trial each (default: 0.15, its best "
                        "low-Re distance setting)")
    p.add_argument("--baseline", nargs="+", default=None, metavar="bfg|GAIT.json",
                   help="BGPS (and bgps-tuned) only: the baseline gait, 'bfg' or a gait JSON "
                        "file from swimbench optimise, e.g. fourier-low-distance-h3.json; several "
                        "train one trial each (default: bfg)")
    p.add_argument("--population-size", type=integer_in(1, MAX_POPULATION), default=None,
                   metavar="K",
                   help="several trials (the cross product of --seed, --action-range and "
                        "--baseline): train them K at a time as one batched population "
                        "(default: all at once); 1 trains them one after another, as a single "
                        "value does (and as trials with --perturbation, and SAC and TD3 trials, "
                        "always do)")
    p.add_argument("--perturbation", nargs="+", type=level, default=None, metavar="NAME=LEVEL",
                   help="domain randomisation: train on swimmers disturbed by start, "
                        "action_noise, mismatch and/or shove at levels in [0, 1], e.g. "
                        "start=0.25 mismatch=0.1 (evaluations stay unperturbed; default: none)")
    p.add_argument("--eval-every", type=step_count, default=None, metavar="STEPS",
                   help="steps between evaluation episodes (default: 25000)")
    p.add_argument("--checkpoint-every", type=step_count, default=None, metavar="STEPS",
                   help="steps between checkpoints, taken at evaluations (default: every "
                        "evaluation)")
    p.add_argument("--n-envs", type=integer_in(1, MAX_N_ENVS), default=None, metavar="N",
                   help="swimmers stepped together (default: 2 for PPO/BGPS, where N must divide "
                        "2048 and N > 2 gives each update only part of an episode; 4 for the "
                        "tuned ones, dividing 4096; 1 for SAC and TD3, the only value; "
                        "phase-DDPG's own default otherwise)")
    p.add_argument("--optimum-dir", default=None, metavar="DIR",
                   help="where to look for fourier-{swimmer}-{task}-h3.json, the Fourier optimum "
                        "the metrics compare to (default: results/optimise)")
    p.add_argument("-o", "--output", "--out", dest="out", default=None, metavar="DIR",
                   help="run folder (default: results/learn/{method}-{swimmer}-{task}"
                        "[-r{range}-{baseline}]-s{seed}); with several trials, the folder "
                        "holding their run folders, named so (default: results/learn) (--out, "
                        "the old spelling, still works for one release)")
    p.add_argument("--resume", action="store_true",
                   help="continue the partial run in --out from its last checkpoint (several "
                        "trials: continue the partial ones, start the new ones, skip the "
                        "finished ones)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_protocol_argument(p)
    p.add_argument("--hyperparams", nargs="+", type=key_value, default=None,
                   metavar="KEY=VALUE",
                   help="override the learner's own settings by name, as the RL Zoo does "
                        "(KEY=VALUE or KEY:VALUE, VALUE a Python literal: learning_rate=1e-4 "
                        "gamma:0.999); a trial with any trains alone; recorded in config.json")
    p.add_argument("--config", default=None, metavar="FILE.toml",
                   help="read the settings from a TOML file whose keys are this command's long "
                        "options (method, swimmer, task, steps, seed, action_range, baseline, "
                        "eval_every, checkpoint_every, n_envs, population_size, optimum_dir, "
                        "output, tensorboard, links, [perturbation], [hyperparams]); a flag "
                        "given too "
                        "wins; config.json records where each setting came from (sources)")
    p.add_argument("-tb", "--tensorboard", "--tensorboard-log", dest="tensorboard", default=None,
                   metavar="DIR",
                   help="write TensorBoard event files of the evaluations (eval/mean_reward, "
                        "eval/distance_m, eval/penalty, charts/SPS) into DIR/{run folder name}")
    p.set_defaults(func=cmd_learn, swimmer=None, task=None)


#: what a learn --config file may hold: the long options, by their names with underscores
CONFIG_KEYS = ("method", "swimmer", "task", "steps", "seed", "action_range", "baseline",
               "eval_every", "checkpoint_every", "n_envs", "population_size", "optimum_dir",
               "output", "tensorboard", "perturbation", "protocol", "hyperparams", "links")
#: the defaults of the options whose parser default is None (so that a given flag is known)
DEFAULTS = {"swimmer": "low", "task": "distance", "steps": LEARN_STEPS, "seed": [0],
            "eval_every": 25_000, "links": LINKS}


def run_record(args) -> dict:
    """With ``--resume`` and ``-o`` naming one run folder: its recorded settings by the option
    names, which stand for the flags left out (the run's own record wins over a config file and
    the defaults); else {}."""
    folder = Path(args.out) if args.resume and args.out else None
    if folder is None or not (folder / CONFIG).is_file():
        return {}
    saved = read_json(folder / CONFIG)
    record = {"method": saved.get("method"), "swimmer": saved.get("swimmer"),
              "task": saved.get("task"), "steps": saved.get("steps"),
              "seed": [saved["seed"]] if "seed" in saved else None,
              "eval_every": saved.get("eval_every"),
              "checkpoint_every": saved.get("checkpoint_every"), "n_envs": saved.get("n_envs"),
              "optimum_dir": saved.get("optimum_dir"), "perturbation": saved.get("perturbation"),
              "protocol": saved.get("variant"), "hyperparams": saved.get("hyperparams"),
              "links": saved.get("links", LINKS)}
    if saved.get("action_range") is not None:
        record.update(action_range=[saved["action_range"]], baseline=[saved["baseline"]])
    return {k: v for k, v in record.items() if v is not None}


def merge_config(args) -> dict:
    """The command's settings: each flag given, else (with ``--resume``) the run folder's
    record, else the --config file's value, else the default; and where each came from
    (``flag``, ``run``, ``config``, ``default``). Bad keys or values raise :class:`UsageError`
    naming the file and the key."""
    data = {}
    if args.config is not None:
        path = Path(args.config)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise UsageError(f"--config {path}: no such file") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
            raise UsageError(f"--config {path}: not valid TOML: {err}") from None
        for key, value in data.items():
            if key not in CONFIG_KEYS:
                raise UsageError(f"--config {path}: unknown key {key!r} (allowed: "
                                 f"{', '.join(CONFIG_KEYS)})")
            if key in ("perturbation", "protocol", "hyperparams") and not isinstance(value, dict):
                raise UsageError(f"--config {path}: {key} must be a table, e.g. [{key}]")
    flags = {"output": args.out, "perturbation": dict(args.perturbation) if args.perturbation
             else None, "hyperparams": dict(args.hyperparams) if args.hyperparams else None,
             "protocol": args.protocol}
    settings, sources = {}, {}
    run = run_record(args)
    for key in CONFIG_KEYS:
        flag = flags[key] if key in flags else getattr(args, key)
        if key == "hyperparams":  # per key: a flag overrides the file's value of the same name
            merged = {**data.get(key, {}), **run.get(key, {}), **(flag or {})}
            settings[key] = merged or None
            sources.update({f"hyperparams.{k}": "flag" if k in (flag or {}) else
                            "run" if k in run.get(key, {}) else "config" for k in merged})
            continue
        if flag is not None:
            settings[key], sources[key] = flag, "flag"
        elif key in run:
            settings[key], sources[key] = run[key], "run"
        elif key in data:
            value = data[key]
            if key in ("seed", "action_range", "baseline") and not isinstance(value, list):
                value = [value]
            settings[key], sources[key] = value, "config"
        else:
            settings[key], sources[key] = DEFAULTS.get(key), "default"
    if settings["method"] is None:
        raise UsageError("the following arguments are required: --method (or method in "
                         "--config)")
    _links(settings, sources, run, args)
    return {"settings": settings, "sources": sources}


def _links(settings: dict, sources: dict, run: dict, args) -> None:
    """The trials' link count: a flag or a config file may only repeat the one a resumed run
    folder records (else one line, exit 2); left to the default, it is the baseline files' (their
    joints + 1; all the same, else one line), else three."""
    if "links" in run and sources["links"] in ("flag", "config") \
            and settings["links"] != run["links"]:
        given = "--links" if sources["links"] == "flag" else f"links in --config {args.config}"
        raise UsageError(f"{args.out} is for a {run['links']}-link swimmer (its {CONFIG} says "
                         f"so), not {settings['links']} links ({given}); leave it out, or name "
                         f"{run['links']}")
    if sources["links"] != "default":
        return
    files = [b for b in settings["baseline"] or [] if b != BFG_NAME and Path(b).is_file()]
    counts = set()
    for file in files:
        try:
            counts.add(FourierGait.load(file).n_joints + 1)
        except ValueError:
            pass  # a bad gait file: LearnConfig names it
    if len(counts) > 1:
        raise UsageError(f"--baseline: the gait files are for swimmers of "
                         f"{' and '.join(map(str, sorted(counts)))} links; one learn trains one "
                         f"link count (give --links, and baselines of its joints)")
    if counts:
        settings["links"], sources["links"] = counts.pop(), "baseline"
    elif settings["links"] == LINKS:
        del sources["links"]  # three links by default: config.json's sources read as before


def level(text: str) -> tuple[str, float]:
    """An argparse type: ``NAME=LEVEL``, a perturbation and its level in [0, 1]."""
    name, sep, value = text.partition("=")
    try:
        number = float(value)
    except ValueError:
        number = math.nan
    if not sep or name not in PERTURBATIONS or not 0.0 <= number <= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not NAME=LEVEL with NAME one of "
                                         f"{', '.join(PERTURBATIONS)} and LEVEL in [0, 1]")
    return name, number


def _say_rounding(method, config) -> None:
    """One line on stderr when the learner's whole updates round the budget or the evaluation
    points up (SB3's learners collect whole rollouts), so that the count is never a surprise."""
    from swimbench.rl.train import evaluation_points

    granularity = getattr(method.agent_class(), "granularity", None)
    if granularity is None:  # a plug-in that does not say
        return
    g = granularity(method, config.resolved()["n_envs"])
    points = evaluation_points(config.steps, config.eval_every, g)
    wanted = [k * config.eval_every for k in range(1, config.steps // config.eval_every + 1)]
    if points[-1] != config.steps or any(p not in points for p in wanted):
        print(f"swimbench: note: {method.id} learns in whole updates of {g:,} steps, so it "
              f"trains {points[-1]:,} steps (--steps {config.steps:,}) and evaluates at "
              f"{', '.join(f'{p:,}' for p in points[:3])}{', ...' if len(points) > 3 else ''}",
              file=sys.stderr)


def _summary(method: str, swimmer: str, task: str, m: dict, out, was: str) -> str:
    optimum = ("" if m["ratio_to_optimal"] is None else
               f", {m['ratio_to_optimal']:.3f} x the Fourier optimum {m['optimal_return']:.2f}")
    body = f", {m['links']} links" if "links" in m else ""
    return (f"{'already finished: ' if was == 'finished' else ''}{method} on {swimmer} Re{body}, "
            f"{task}: final return {m['final_return']:.2f} (best {m['best_return']:.2f}), "
            f"{m['ratio_to_bfg']:.3f} x BFG {m['bfg_return']:.2f}{optimum}; "
            f"{m['steps']} steps at {m['steps_per_second']:.0f} steps/s; {out}")


def cmd_learn(args) -> int:
    # imported here: the learners bring torch and SB3, which every ``swimbench --help`` would
    # otherwise pay for
    from swimbench.rl.runs import run_state
    from swimbench.rl.train import (DEFAULT_OUT_DIR, Diverged, LearnConfig, check_population,
                                    train, train_population)

    merged = merge_config(args)
    s, sources = merged["settings"], merged["sources"]
    if s["method"] not in methods.learners():
        raise UsageError(f"argument --method: unknown method {s['method']!r}; choose one of "
                         f"{', '.join(methods.learners())}")
    method = methods.get(s["method"])
    bgps_only = [flag for flag, key in (("--action-range", "action_range"),
                                        ("--baseline", "baseline")) if s[key] is not None]
    if not method.residual and bgps_only:
        residual = " or ".join(m for m in methods.learners() if methods.get(m).residual)
        raise UsageError(f"{' and '.join(bgps_only)} applies to --method {residual} only")
    if s["steps"] < s["eval_every"]:
        raise UsageError(f"--steps {s['steps']:,} is below one evaluation interval (--eval-every "
                         f"{s['eval_every']:,}); give --eval-every {s['steps']} or less, or more "
                         f"--steps")
    if s["tensorboard"] is not None:
        output_dir(Path(s["tensorboard"]), "--tensorboard")
    configs = []
    for seed, r, baseline in itertools.product(s["seed"], s["action_range"] or [None],
                                               s["baseline"] or [None]):
        extra = {key: value for key, value in (("action_range", r), ("baseline", baseline))
                 if value is not None}
        try:
            configs.append(LearnConfig(s["method"], s["swimmer"], s["task"], steps=s["steps"],
                                       seed=seed, eval_every=s["eval_every"],
                                       checkpoint_every=s["checkpoint_every"],
                                       n_envs=s["n_envs"], optimum_dir=s["optimum_dir"],
                                       perturbation=dict(s["perturbation"] or {}),
                                       hyperparams=s["hyperparams"], variant=s["protocol"],
                                       links=s["links"], **extra))
        except ValueError as err:
            raise UsageError(str(err)) from None
    # the final checkpoint is kept, so that a finished run can be extended (--resume --steps N)
    logging = dict(tensorboard=s["tensorboard"], sources=sources, keep_final=True)
    label = (s["method"], s["swimmer"], s["task"])
    if len(configs) == 1:
        out = output_dir(Path(s["output"]) if s["output"] else
                         DEFAULT_OUT_DIR / configs[0].run_name(), "--out")
        was = run_state(out)
        if (was == "partial") == bool(args.resume) and was != "finished":  # it will train
            _say_rounding(method, configs[0])
        try:
            m = train(configs[0], out, resume=args.resume, progress=not args.no_progress,
                      **logging)
        except Diverged as err:  # stopped, its folder partial at its last checkpoint
            print(err)
            return 1
        print(_summary(*label, m, out, was))
        return 0
    names = [c.run_name() for c in configs]
    if len(set(names)) < len(names):
        raise UsageError("two trials would share a run folder (a repeated --seed, "
                         "--action-range or --baseline value?)")
    parent = output_dir(Path(s["output"]) if s["output"] else DEFAULT_OUT_DIR, "--out")
    outs = [output_dir(parent / name, "--out") for name in names]
    was = [run_state(o) for o in outs]
    size = s["population_size"] or len(configs)
    # one trial at a time (for a learner with a population, each a population of one): a learner
    # without a population; domain-randomised trials, unless its population draws each agent's
    # own disturbances (PPO/BGPS); trials with hyperparameters of their own
    if size == 1 or method.population is None or (s["perturbation"]
                                                  and not method.perturbed_population) \
            or s["hyperparams"] or (args.resume and "finished" in was):  # (extensions: alone)
        for out, state in zip(outs, was):  # bad input first, as train() would find it
            if state == "partial" and not args.resume:
                raise UsageError(f"{out} holds a partial run; pass --resume to continue it, or "
                                 f"choose another --out")
        _say_rounding(method, configs[0])

        def alone(config, out, state):
            try:
                return train(config, out, resume=args.resume and state == "partial",
                             progress=not args.no_progress, **logging)
            except Diverged as err:
                return {"diverged": str(err)}

        results = [alone(c, o, w) for c, o, w in zip(configs, outs, was)]
    else:
        check_population(configs, outs, resume=args.resume)  # before any work
        _say_rounding(method, configs[0])
        results = []
        for start in range(0, len(configs), size):
            chunk = slice(start, start + size)
            results += train_population(configs[chunk], outs[chunk], resume=args.resume,
                                        progress=not args.no_progress, **logging)
    failed = 0
    for out, state, m in zip(outs, was, results):
        if "diverged" in m:
            failed += 1
            print(m["diverged"])
        else:
            print(_summary(*label, m, out, state))
    return 1 if failed else 0

"""``swimbench score``: any controller on the benchmark's problems, set beside the published table.

A controller is named by a string:

* ``bfg``, or a gait JSON file (``swimbench optimise`` output, or one written by hand);
* a JSON file of recorded ``"actions"`` (a ceiling file, a run's ``actions.json``);
* a training run folder: the documented unit of replay, which rebuilds the run's action map
  (:func:`swimbench.rl.runs.load_run_policy`) and fixes the run's own swimmer and task;
* an SB3 policy zip with the registry method whose wrapper it needs (``method=``; a residual
  method also needs its ``baseline`` and ``action_range``): a zip that cannot be replayed
  correctly on its own is refused, naming its run folder when it sits in one;
* ``module:function``, a Python callable mapping an observation (alpha_1, alpha_2, theta, t) to
  joint velocities in rad/s, or a controller factory ``(swimmer, task, variant) -> policy``
  (a function of three parameters, as a plug-in controller's record names it);
* the id of a registered plug-in controller (:mod:`swimbench.methods`).

A target also fixes the swimmer's link count when it has one (:func:`links_of`): a result file's
``links``, a gait's joints, an action sequence's columns, a run folder's config (three links when
it names none); ``bfg`` is the serpenoid of whatever count is asked for (BFG for three).

Each problem's score is its deterministic return, the return as a multiple of BFG's, as a share
of the Fourier-N optimum's and of the ceiling's, and the rank it would take among the published
table's cells of that problem (``report-table1.json`` of a results directory; the references
come from the same file). With ``robustness`` the controller also plays the results directory's
robustness settings (its ``[robustness]`` perturbations, levels and held-out seeds).

This module sits with the command line above every layer: it reads result files through the
results format and loads learners' policies only when a target needs them.
"""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path

import numpy as np

from swimbench import methods
from swimbench.bench.config import from_dict
from swimbench.bench.layout import BENCH_FILE
from swimbench.evaluation import ActionReplay, run_episode
from swimbench.gaits import BFG_NAME, FourierGait, GaitPolicy, bfg, check_playable
from swimbench.io import read_json, read_user_json
from swimbench.protocol import LINKS, SWIMMERS, TASKS, check_links
from swimbench.run_folder import CONFIG
from swimbench.variants import Variant

#: where the published study's results lie in a checkout of the repository
DEFAULT_RESULTS = Path("published/paper")
TABLE_FILE = "report-table1.json"


class ScoreError(ValueError):
    """A target or a reference that cannot be scored; the message is one line."""


def resolve(target: str, method: str | None = None, baseline: str | None = None,
            action_range: float | None = None, protocol: dict | None = None,
            links: int | None = None):
    """The policy a target names, its label, its own (swimmer, task) or ``None`` when it plays on
    any problem, the protocol variant it plays under (:func:`protocol_of`: the one it records,
    else ``protocol``, by default the paper's; a gait is checked playable under it) and the link
    count of the swimmer it plays (:func:`links_of`: its own, else ``links``, by default three)."""
    path = Path(target)
    zip_only = [flag for flag, v in (("method", method), ("baseline", baseline),
                                     ("action_range", action_range)) if v is not None]
    if zip_only and path.suffix != ".zip":
        raise ScoreError(f"{', '.join(zip_only)} applies to an SB3 policy zip only, not {target}")
    given = Variant.make(protocol)
    if target == BFG_NAME:
        n = links_of(None, links, target)
        return GaitPolicy(bfg(n)), BFG_NAME, None, given.check_bfg(n), n
    if target in methods.ids(learned=False) and methods.get(target).controller is not None:
        n = links_of(LINKS, links, target, "a plug-in controller's factory takes no link count")
        return _Factory(methods.get(target).controller_function()), target, None, given, n
    if path.is_dir():
        from swimbench.rl.runs import load_run_policy  # torch: only for a learner's policy

        policy, swimmer, task = load_run_policy(path)
        config = read_json(path / CONFIG)
        return policy, str(path), (swimmer, task), protocol_of(
            Variant.of_record(config), protocol, str(path)), links_of(
            config.get("links", LINKS), links, str(path))
    if path.suffix == ".zip":
        return (*_zip(path, method, baseline, action_range, given), given,
                links_of(LINKS, links, str(path), "a policy zip is scored on three links"))
    if path.exists():
        data = read_user_json(path)
        # the protocol a result file records (None: a gait alone, which plays under any)
        records = isinstance(data, dict) and bool({"variant", "settings", "swimmer"} & set(data))
        variant = protocol_of(Variant.of_record(data) if records else None, protocol, target)
        own = (data["swimmer"], data["task"]) if isinstance(data, dict) and {
            "swimmer", "task"} <= set(data) else None  # the problem a result file is for
        if isinstance(data, dict) and "actions" in data:
            actions = np.asarray(data["actions"], dtype=float)
            if actions.ndim != 2 or actions.shape[1] < 2 or not np.all(np.isfinite(actions)):
                raise ScoreError(f"{target}: 'actions' must be rows of finite joint velocities, "
                                 f"one per joint, got shape {actions.shape}")
            n = links_of(_recorded_links(data, actions.shape[1] + 1, target), links, target)
            return ActionReplay(actions), str(path), own, variant, n
        gait = FourierGait.load(path)
        n = links_of(_recorded_links(data, gait.n_joints + 1, target), links, target)
        gait = check_playable(gait, str(path), **variant.limits())
        return GaitPolicy(gait), str(path), own, variant, n
    if ":" in target:
        return _callable(target), target, None, given, links_of(None, links, target)
    raise ScoreError(f"{target}: no such gait file, actions file, run folder or policy zip "
                     f"(or use 'bfg', or module:function)")


def _recorded_links(data, from_content: int, target: str) -> int:
    """The link count a file is for: its ``links``, which must be what its gait's joints or its
    actions' columns say (``from_content``), or that alone."""
    recorded = data.get("links", from_content) if isinstance(data, dict) else from_content
    if recorded != from_content:
        raise ScoreError(f"{target}: it says links = {recorded!r}, but its gait or actions are "
                         f"for a swimmer of {from_content} links")
    try:
        return check_links(recorded)
    except ValueError as err:
        raise ScoreError(f"{target}: {err}") from None


def links_of(recorded: int | None, given: int | None, label: str, why: str = "") -> int:
    """The link count a target plays with: the one it records (a result file's, a gait's, a run
    folder's), which ``given`` (``--links``) may only repeat; else ``given``, by default three.
    A refusal is one line naming both (``why`` says where a fixed count comes from)."""
    if recorded is None:
        return LINKS if given is None else check_links(given)
    if given is not None and given != recorded:
        reason = why or "its record says so"
        raise ScoreError(f"{label} is for a {recorded}-link swimmer ({reason}), not {given} "
                         f"links; leave out --links, or name {recorded}")
    return recorded


def _zip(path: Path, method, baseline, action_range, variant: Variant):
    folder = path.parent
    if (folder / CONFIG).is_file():
        raise ScoreError(f"{path} belongs to the run folder {folder}: score the folder, which "
                         f"replays the policy with the action map it was trained with")
    if method is None:
        raise ScoreError(f"{path}: an SB3 policy zip needs the method whose wrapper plays it "
                         f"(--method, one of {', '.join(methods.learners())})")
    from swimbench.rl.actions import UnitActions  # torch: only for a learner's policy
    from swimbench.rl.bgps import load_baseline, residual_actions

    spec = methods.get(method)
    if not spec.learned or spec.trains_as != spec.id:
        raise ScoreError(f"{method} is not a learner (choose one of "
                         f"{', '.join(methods.learners())})")
    if spec.action == "residual":
        if baseline is None or action_range is None:
            raise ScoreError(f"{path}: a {method} policy is a residual on a baseline gait: give "
                             f"its --baseline and --action-range, or score its run folder")
        action_map = residual_actions(load_baseline(baseline, **variant.limits())[0],
                                      action_range, variant.v_max)
    else:
        if baseline is not None or action_range is not None:
            raise ScoreError(f"--baseline and --action-range apply to a residual method, not "
                             f"{method}")
        action_map = None if spec.action == "own" else UnitActions(variant.v_max)
    if spec.policy_file != path.name and path.suffix != Path(spec.policy_file).suffix:
        raise ScoreError(f"{path}: a {method} policy is a {spec.policy_file} file")
    try:
        policy = spec.agent_class().replay(path, action_map, spec)
    except (OSError, KeyError, RuntimeError, ValueError) as err:
        raise ScoreError(f"{path}: not a {method} policy ({type(err).__name__})") from None
    space = getattr(getattr(policy, "policy", None), "observation_space", None)
    width = getattr(space, "shape", (LINKS + 1,))[0]
    if width != LINKS + 1:  # (its observations: the N - 1 joint angles, theta, t)
        raise ScoreError(f"{path}: a policy of a {width - 1}-link swimmer (observations of "
                         f"{width}); a policy zip is scored on three links: score its run "
                         f"folder, which records its link count")
    return policy, str(path), None


def _callable(target: str):
    module, _, name = target.partition(":")
    try:
        function = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as err:
        raise ScoreError(f"{target}: cannot import it ({type(err).__name__}: {err})") from None
    if not callable(function):
        raise ScoreError(f"{target} is not callable")
    try:
        factory = len(inspect.signature(function).parameters) == 3
    except (TypeError, ValueError):
        factory = False
    return _Factory(function) if factory else function


class _Factory:
    """A ``(swimmer, task, variant) -> policy`` function, made into a policy per problem by
    :func:`score`."""

    def __init__(self, function):
        self.function = function


def _table(results: Path) -> dict:
    """(swimmer, task) -> the table's cells of that problem, and the references."""
    path = results / TABLE_FILE
    if not path.is_file():
        raise ScoreError(f"{results}: no {TABLE_FILE} to compare with (a results directory "
                         f"after swimbench report, e.g. {DEFAULT_RESULTS} of the repository; "
                         f"or pass no_references)")
    rows: dict = {}
    for cell in read_json(path)["cells"]:
        rows.setdefault((cell["swimmer"], cell["task"]), []).append(cell)
    return rows


def _references(cells: list[dict]) -> dict:
    by = {c["method"]: c for c in cells}
    optimal = by.get(methods.OPTIMAL.id)
    return {"bfg_return": by[methods.BFG.id]["mean"] if methods.BFG.id in by else None,
            "optimal_return": None if optimal is None else optimal["mean"],
            "optimal_label": methods.OPTIMAL.id if optimal is None else optimal["label"],
            "ceiling_return": next((c["ceiling"] for c in cells if c.get("ceiling") is not None),
                                   None)}


def _ratio(value: float, reference: float | None) -> float | None:
    return None if reference is None or reference <= 0 else value / reference


def score(target: str, swimmer: str | list | None = None, task: str | list | None = None,
          results=None, robustness: bool = False, method: str | None = None,
          baseline: str | None = None, action_range: float | None = None,
          references: bool = True, protocol: dict | None = None) -> dict:
    """Score a controller (the module docstring) on problems of the benchmark.

    :param target: what to score (the module docstring).
    :param swimmer: ``low``, ``high``, a list of them, or ``None``: all (a run folder's own).
    :param task: likewise ``distance``/``energy``.
    :param results: the results directory whose ``report-table1.json`` gives the references and
        the cells to rank among (default ``published/paper``).
    :param robustness: also play that directory's robustness settings.
    :param method, baseline, action_range: the wrapper an SB3 policy zip needs.
    :param references: compare with the table (``False``: returns only).
    :param protocol: a protocol variant's settings (:class:`~swimbench.variants.Variant`) for a
        target that records none (a target that does plays under its own).
    :return: ``{"target", "problems": [...]}``, one record per problem with ``return``,
        ``distance_m``, ``penalty``, ``bfg_return``, ``x_bfg``, ``optimal_return`` (and its
        ``optimal_label``), ``pct_optimal``, ``ceiling_return``, ``pct_ceiling``, ``rank`` (1 =
        best), ``of`` (the row's cells and this one)
        and ``next_above`` (the label of the cell just above it, ``None``: none), and with
        ``robustness`` a ``robustness`` list of (setting, mean return, IQM).
    :raises ScoreError: one line, before any episode is played, for bad input.
    """
    policy, label, own, variant, links = resolve(target, method, baseline, action_range, protocol)
    problems = _problems(swimmer, task, own, label)
    results = Path(results) if results is not None else DEFAULT_RESULTS
    if links != LINKS and (references or robustness):
        raise ScoreError(f"{label} is for a {links}-link swimmer; the table's references and "
                         f"robustness settings are the three-link benchmark's (pass no "
                         f"references)")
    table = _table(results) if references else {}
    settings = _robustness_settings(results) if robustness else []
    if references and not variant.is_default:
        raise ScoreError(f"{label} was made under the protocol variant {variant.label()}; the "
                         f"table's references are the default protocol's (pass no references)")
    records = []
    for s, t in problems:
        play = policy.function(s, t, variant) if isinstance(policy, _Factory) else policy
        episode = run_episode(play, task=t, **variant.env_kwargs(s, links))
        record = {"swimmer": s, "task": t, "return": episode["return"],
                  "distance_m": episode["distance_m"], "penalty": episode["penalty"]}
        if references:
            cells = table.get((s, t))
            if not cells:
                raise ScoreError(f"{results / TABLE_FILE} has no cells for {s}-{t}")
            ref = _references(cells)
            value = episode["return"]
            means = [c["mean"] for c in cells if c.get("mean") is not None]
            x_bfg, optimal, ceiling = (_ratio(value, ref["bfg_return"]),
                                       _ratio(value, ref["optimal_return"]),
                                       _ratio(value, ref["ceiling_return"]))
            record.update(
                **ref, x_bfg=x_bfg, pct_optimal=None if optimal is None else 100 * optimal,
                pct_ceiling=None if ceiling is None else 100 * ceiling,
                rank=1 + sum(m > value for m in means), of=len(means) + 1,
                next_above=min((c for c in cells if c.get("mean") is not None
                                and c["mean"] > value), key=lambda c: c["mean"],
                               default={}).get("label"))
        if settings:
            record["robustness"] = [_play_setting(play, s, t, name, p, seeds, steps)
                                    for name, p, seeds, steps in settings]
        records.append(record)
    return {"target": label, "links": links, "results": str(results) if references else None,
            "problems": records}


def protocol_of(recorded: Variant | None, given: dict | None, label: str) -> Variant:
    """The protocol a target plays under: the one it records (a run folder's, a result
    file's), which ``given`` (the ``--protocol`` settings) may only repeat; else ``given``, by
    default the paper's."""
    if recorded is None:
        return Variant.make(given)
    if given is not None and Variant.make(given) != recorded:
        raise ScoreError(f"{label} was made under {recorded.label()} (its record says so), not "
                         f"{Variant.make(given).label()}; leave out --protocol")
    return recorded


def problem_of(own, swimmer: str | None, task: str | None, label: str) -> tuple[str, str]:
    """The one problem a target plays on: its own (a run folder's, a result file's), which a
    flag may only repeat; else the flags', by default low Re distance."""
    if own is None:
        return swimmer or SWIMMERS[0], task or TASKS[0]
    if (swimmer is not None and swimmer != own[0]) or (task is not None and task != own[1]):
        raise ScoreError(f"{label} was made for {own[0]} Re {own[1]} (its record says so); leave "
                         f"out --swimmer and --task, or name that problem")
    return own


def _problems(swimmer, task, own, label) -> list[tuple[str, str]]:
    def chosen(value, allowed, what):
        values = allowed if value is None else [value] if isinstance(value, str) else list(value)
        bad = [v for v in values if v not in allowed]
        if bad or not values:
            raise ScoreError(f"unknown {what} {bad[0] if bad else values!r}; choose from "
                             f"{', '.join(allowed)}")
        return values

    swimmers, tasks = chosen(swimmer, SWIMMERS, "swimmer"), chosen(task, TASKS, "task")
    if own is None:
        return [(s, t) for s in swimmers for t in tasks]
    if (swimmer is not None and own[0] not in swimmers) or (task is not None
                                                            and own[1] not in tasks):
        raise ScoreError(f"{label} was made for {own[0]} Re {own[1]}; it is scored on its own "
                         f"problem (leave out --swimmer and --task)")
    return [own]


def _robustness_settings(results: Path) -> list:
    bench = results / BENCH_FILE
    if not bench.is_file():
        raise ScoreError(f"{results}: no {BENCH_FILE}, so no robustness settings to play")
    config = from_dict(read_json(bench)["config"], source=str(bench))
    rob = config.robustness
    if rob is None:
        raise ScoreError(f"{results}: its config has no [robustness] section")
    return [(name, p, rob.episode_seeds[:1] if p is None else rob.episode_seeds, rob.steps)
            for name, p in rob.settings]


def _play_setting(policy, swimmer, task, name, perturbation, seeds, steps) -> dict:
    returns = np.array([run_episode(policy, swimmer, task, seed=seed, max_steps=steps,
                                    perturbation=perturbation)["return"] for seed in seeds])
    low, high = np.percentile(returns, [25, 75])
    middle = returns[(returns >= low) & (returns <= high)]
    return {"setting": name, "episodes": len(returns), "mean": float(returns.mean()),
            "iqm": float(middle.mean() if middle.size else returns.mean())}


def format_score(result: dict) -> str:
    """The text ``swimbench score`` prints: one line per problem (and per robustness setting)."""
    lines = []
    for r in result["problems"]:
        body = "" if result.get("links", LINKS) == LINKS else f", {result['links']} links,"
        line = (f"{result['target']} on {r['swimmer']} Re{body} {r['task']}: "
                f"return {r['return']:.2f}")
        if "rank" in r:
            parts = [f"{r['x_bfg']:.3f} x BFG" if r["x_bfg"] is not None else "BFG n/a",
                     f"{r['pct_optimal']:.1f} % of {r['optimal_label']}"
                     if r["pct_optimal"] is not None else f"{r['optimal_label']} n/a",
                     f"{r['pct_ceiling']:.1f} % of the ceiling" if r["pct_ceiling"] is not None
                     else "ceiling n/a",
                     f"rank {r['rank']} of {r['of']} in the published table"
                     + (f" (below {r['next_above']})" if r["next_above"] else " (the best)")]
            line += ", " + ", ".join(parts)
        lines.append(line)
        for s in r.get("robustness", ()):
            lines.append(f"  {s['setting']}: mean {s['mean']:.2f}, IQM {s['iqm']:.2f} over "
                         f"{s['episodes']} episode(s)")
    return "\n".join(lines)

"""The method registry (swimbench.methods): one place per method fact, read by every layer."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from swimbench import methods
from swimbench.bench.config import ConfigError, from_dict
from swimbench.bench.plan import plan

ROOT = Path(__file__).resolve().parents[1]
#: the project's code: every layer (the registry itself excepted)
LAYERS = ("swimbench", "optim", "rl", "bench", "reports")
#: where a method's id may be written out: the registry; the gait BFG naming itself; the package
#: exporting the function bfg by name
ALLOWED = {("swimbench", "methods.py"): None, ("swimbench", "gaits.py"): {"bfg"},
           ("swimbench", "__init__.py"): {"bfg"}}


def _literals(path: Path):
    """(line, value) of every string constant in a module, docstrings left out."""
    tree = ast.parse(path.read_text(), str(path))
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docstrings.add(id(body[0].value))
    # attribute docstrings (a string statement after a field) are documentation too
    for node in ast.walk(tree):
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
            docstrings.add(id(node.value))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and id(node) not in docstrings:
            yield node.lineno, node.value


def method_literals(ids, roots=LAYERS, base=ROOT):
    """Every string constant outside the registry that is a method id, or a method id with an
    action range (``bgps:0.15``): (file, line, value)."""
    found = []
    for root in roots:
        for path in sorted((base / root).rglob("*.py")):
            rel = path.relative_to(base)
            allowed = ALLOWED.get((rel.parts[0], rel.name), set())
            if allowed is None:
                continue
            for line, value in _literals(path):
                head = value.partition(":")[0]
                if head in ids and value not in allowed:
                    found.append((str(rel), line, value))
    return found


def test_no_method_name_outside_the_registry():
    found = method_literals(set(methods.ids()))
    assert not found, "method ids written outside swimbench/methods.py: " + ", ".join(
        f"{f}:{line} {v!r}" for f, line, v in found)


def test_the_literal_check_finds_a_method_name(tmp_path):
    """The check above can fail: a module comparing against a method id is caught."""
    (tmp_path / "rl").mkdir()
    (tmp_path / "rl" / "x.py").write_text(
        '"""doc: ppo is fine here"""\ndef f(m):\n    return m == "bgps-tuned" or m == "td3:0.1"\n')
    found = method_literals({"bgps-tuned", "td3"}, roots=("rl",), base=tmp_path)
    assert [v for _, _, v in found] == ["bgps-tuned", "td3:0.1"]


def test_records_are_consistent():
    for m in methods.all_methods():
        assert methods.get(m.id) is m
        if m.learned:
            trains = methods.get(m.trains_as)
            assert trains.agent is not None, m.id
            assert trains.trains_as == trains.id, m.id
        if m.ranged:
            assert m.residual and m.column(0.15) == f"{m.id}:0.15"
            assert methods.label(m.column(0.15)) == f"{m.display()} (0.15)"
        if m.population_envs is not None:
            assert m.population is not None or methods.get(m.trains_as).population is not None
    orders = [m.order for m in methods.all_methods()]
    assert orders == sorted(orders)


def test_unknown_method_is_one_line():
    with pytest.raises(methods.RegistryError, match=r"unknown method 'nope'; choose one of bfg"):
        methods.get("nope:0.1")


def test_bad_records_are_refused():
    with pytest.raises(methods.RegistryError, match="action range"):
        methods.Method("x", "X", 99, ranged=True, agent="a:b")
    with pytest.raises(methods.RegistryError, match="agent"):
        methods.Method("x", "X", 99)
    with pytest.raises(methods.RegistryError, match="already registered"):
        methods.register(methods.Method("ppo", "X", 99, agent="a:b"))


def test_n_envs_facts_equal_the_learners():
    """The registry's swimmer counts are the PPO settings' own (one fact, checked at the
    learner), and phase-DDPG's default is its arguments'."""
    from swimbench.rl import ppo
    from swimbench.rl.phase_ddpg import PhaseDDPGArgs

    for m in methods.all_methods():
        if m.settings_key in ppo.SETTINGS:
            s = ppo.SETTINGS[m.settings_key]
            assert (m.n_envs, m.n_envs_divides, m.population_envs) == \
                (s.n_envs, s.steps_per_update, s.n_envs), m.id
    assert methods.PHASE_DDPG.default_n_envs() == PhaseDDPGArgs().n_envs
    assert methods.PHASE_DDPG.warm_up() == PhaseDDPGArgs().learning_starts


GRID = {"name": "t", "swimmers": ["low"], "tasks": ["distance"], "seeds": 1,
        "methods": ["bfg", "ppo", "bgps-tuned"],
        "optimise": {"harmonics": 1, "sweep": [], "ceiling": False},
        "learn": {"steps": 4096, "eval_every": 4096, "action_ranges": [0.15]}}
ROBUST = {"perturbations": ["shove"], "levels": [0.5], "episodes": 1, "first_seed": 100,
          "steps": 10, "controllers": ["bfg"], "mpc_horizon": 2, "dr_level": 0.25}


def test_robustness_takes_a_ranged_library_learner():
    """The drift the registry ends: bgps-tuned is ranged everywhere, so its id with a range is
    accepted and planned, and without one it is refused at validation."""
    config = from_dict({**GRID, "robustness": {**ROBUST, "learners": ["bgps-tuned:0.15"]}})
    keys = {job.key for job in plan(config)}
    assert "learn low-distance bgps-tuned:0.15 dr seed0" in keys
    with pytest.raises(ConfigError, match="bgps-tuned.*name one of the grid's action ranges"):
        from_dict({**GRID, "robustness": {**ROBUST, "learners": ["bgps-tuned"]}})


def test_a_learner_may_train_at_a_budget_of_its_own(tmp_path):
    """learn.budgets: checked at validation, planned, recorded by an extension of a results
    directory, refused when it would change trials the directory has, and said in the label."""
    from swimbench.bench.runner import open_results
    from swimbench.reports.results import load_results

    grid = {**GRID, "methods": ["bfg", "ppo"]}
    for budgets, culprit in (({"bfg": 4096}, "learn.budgets.bfg: is not a learning method"),
                             ({"td3": 4096}, "learn.budgets.td3: is not a learning method"),
                             ({"ppo": 100}, "learn.budgets.ppo: must be an integer from")):
        with pytest.raises(ConfigError, match=culprit):
            from_dict({**grid, "learn": {**grid["learn"], "budgets": budgets}})
    base = from_dict(grid)
    open_results(base, tmp_path)
    wider = from_dict({**grid, "methods": ["bfg", "ppo", "ars"],
                       "learn": {**grid["learn"], "budgets": {"ars": 8000}}})
    steps = {j.params["method"]: j.params["steps"] for j in plan(wider) if j.kind == "learn"}
    assert steps == {"ppo": 4096, "ars": 8000}
    bench = open_results(wider, tmp_path)
    assert bench["config"]["learn"]["budgets"] == {"ars": 8000}
    assert bench["extensions"][-1]["added_budgets"] == {"ars": 8000}
    res = load_results(tmp_path)
    assert res.label("ars") == "ARS [0.008 M steps]" and res.label("ppo") == "PPO"
    changed = from_dict({**grid, "methods": ["bfg", "ppo", "ars"],
                         "learn": {**grid["learn"], "budgets": {"ars": 6000}}})
    with pytest.raises(ValueError, match="learn.budgets.ars is 8000 there, 6000 here"):
        open_results(changed, tmp_path)
    open_results(base, tmp_path)  # a subset without the budget runs its own jobs


def test_every_method_has_a_colour_of_its_own():
    """Figures draw methods side by side (figure 3's learners from scratch beside BFG and
    Optimal-N, the N-link page's every method, the headline's every row): no two share one."""
    colours = [m.colour for m in methods.all_methods()]
    assert None not in colours and len(set(colours)) == len(colours)

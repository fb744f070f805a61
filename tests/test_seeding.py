"""More seeds per cell (``learn.cell_seeds``, the results directory's seeds file) and the
``[seeding]`` rule that adds them where a verdict is undecided (:mod:`swimbench.seeding`), on a
synthetic results folder whose trials a fake bench fabricates (no training)."""

import json
import math

import pytest

from swimbench import seeding
from swimbench.bench import layout
from swimbench.bench.config import ConfigError, cell_key, from_dict, parse_cell_key
from swimbench.bench.plan import plan
from swimbench.cli import main
from swimbench.io import write_json
from swimbench.reports import markdown as pages
from swimbench.reports.results import load_results
from swimbench.reports.table import build_table
from swimbench.reports.verdicts import judge

BFG = {"distance": 100.0, "energy": 75.0}


def _grid(**changes) -> dict:
    """Low Re, both tasks, BFG and PPO, 5 seeds, a tiny budget; the rule at its defaults but a
    step of 2 (so that it needs several rounds to reach the cap)."""
    return {"name": "seeding", "swimmers": ["low"], "tasks": ["distance", "energy"], "seeds": 5,
            "methods": ["bfg", "ppo"], "optimise": {"sweep": [], "ceiling": False},
            "learn": {"steps": 4000, "eval_every": 2000}, "seeding": {"step": 2}, **changes}


def undecided_forever(seed: int) -> float:
    """low-distance PPO: its claim-2a check (at most half of BFG) reads undecided at 5, 7, 9 and
    10 seeds (P(holds) 0.17, 0.47, 0.58, 0.74)."""
    return 40 + 14 * math.sin(1.7 * seed + 0.3)


def decided_once_extended(seed: int) -> float:
    """Undecided at 5 seeds, as above; the seeds added are all far below half of BFG, so that
    the check holds once there are 9."""
    return undecided_forever(seed) if seed < 5 else 5.0


def far_below(seed: int) -> float:
    """low-energy PPO: far below half of BFG at any count: claim 2a holds (P = 1)."""
    return 5.0 + seed % 3


class FakeBench:
    """``run_bench``'s signature; writes bench.json, BFG's evaluations and every unfinished
    learning trial the plan has (the seeds file's included), with ``returns[task](seed)`` as
    its final return (``returns[task, method_id]`` where given). Refuses to run more than
    ``limit`` times (a rule that never stops)."""

    def __init__(self, returns: dict, limit: int = 8):
        self.returns, self.limit, self.calls = returns, limit, []

    def __call__(self, config, out, **options):
        self.calls.append((config, options))
        assert len(self.calls) <= self.limit, "the rule does not stop"
        if options.get("dry_run"):
            return 0
        write_json(out / layout.BENCH_FILE, {"config": config.to_dict()})
        for task, value in BFG.items():
            write_json(layout.evaluation_path(out, "bfg", "low", task), {"return": value})
        for job in plan(layout.with_added_seeds(config, out)):
            if job.kind == "learn" and not job.done(out):
                score = self.returns.get((job.task, job.params["method_id"]),
                                         self.returns.get(job.task))
                value = score(job.params["seed"])
                write_json(job.output(out), {"final_return": value, "last_mean_return": value,
                                             "steps": job.params["steps"]})
        return 0


def _seeds_on_disk(out, task: str) -> list[int]:
    folder = out / "runs" / f"low-{task}" / "ppo"
    return sorted(int(p.name[4:]) for p in folder.glob("seed*") if (p / "metrics.json").exists())


def test_the_rule_adds_seeds_to_exactly_the_undecided_cells_up_to_the_cap(tmp_path, capsys):
    config = from_dict(_grid())
    bench = FakeBench({"distance": undecided_forever, "energy": far_below})
    assert seeding.run(config, tmp_path, bench=bench) == 0
    record = json.loads((tmp_path / layout.SEEDS_FILE).read_text())
    # only the undecided check's cell, 5 -> 7 -> 9 -> 10 seeds (the cap), then nothing added
    assert record["cells"] == {"low-distance ppo": 10}
    assert [r["added"] for r in record["rounds"]] == [{"low-distance ppo": [5, 6]},
                                                      {"low-distance ppo": [7, 8]},
                                                      {"low-distance ppo": [9]}]
    assert all(r["undecided"][0]["claim"] == "2a" and r["undecided"][0]["cells"]
               == ["low-distance ppo"] and 0.1 < r["undecided"][0]["probability"] < 0.9
               for r in record["rounds"])
    assert len(bench.calls) == 4  # the bench, then once after each round that added seeds
    assert _seeds_on_disk(tmp_path, "distance") == list(range(10))
    assert _seeds_on_disk(tmp_path, "energy") == list(range(5))  # decided: left alone
    assert "nothing to add" in capsys.readouterr().out
    # the report reads the added trials, and Table 1's cell says how many
    res = load_results(tmp_path)
    cells = {(c.task, c.method): c for c in build_table(res)}
    assert (len(cells["distance", "ppo"].values), cells["distance", "ppo"].planned) == (10, 10)
    assert (len(cells["energy", "ppo"].values), cells["energy", "ppo"].planned) == (5, 5)
    table = pages.table_markdown(res, list(cells.values())).split("### ")
    assert "(n = 10)" in table[1] and "(n = " not in table[2]  # distance, then energy
    assert "1 cell(s) have more seeds" in pages.grid_line(res)
    # a config without the rule plans the same trials from the folder (a fresh clone)
    plain = from_dict({k: v for k, v in _grid().items() if k != "seeding"})
    assert all(j.done(tmp_path) for j in plan(layout.with_added_seeds(plain, tmp_path)))
    assert seeding.run(plain, tmp_path, bench=FakeBench({})) == 0


def test_the_rule_stops_once_the_added_seeds_decide_the_verdict(tmp_path):
    bench = FakeBench({"distance": decided_once_extended, "energy": far_below})
    assert seeding.run(from_dict(_grid()), tmp_path, bench=bench) == 0
    record = json.loads((tmp_path / layout.SEEDS_FILE).read_text())
    # undecided at 5 and 7 seeds, decided (holds) at 9: below the cap, no fourth round
    assert record["cells"] == {"low-distance ppo": 9} and len(record["rounds"]) == 2
    assert len(bench.calls) == 3


def test_nothing_undecided_adds_nothing_and_writes_no_file(tmp_path):
    bench = FakeBench({"distance": far_below, "energy": far_below})
    assert seeding.run(from_dict(_grid()), tmp_path, bench=bench) == 0
    assert len(bench.calls) == 1 and not (tmp_path / layout.SEEDS_FILE).exists()


def test_the_rule_extends_only_the_cells_of_its_methods(tmp_path):
    config = from_dict(_grid(methods=["bfg", "ppo", "phase-ddpg"],
                             seeding={"methods": ["phase-ddpg"]}))
    bench = FakeBench({"distance": undecided_forever, "energy": far_below,
                       ("distance", "phase-ddpg"): far_below})
    assert seeding.run(config, tmp_path, bench=bench) == 0  # PPO's undecided cell left alone
    assert len(bench.calls) == 1 and not (tmp_path / layout.SEEDS_FILE).exists()
    assert from_dict(_grid()).seeding.methods == ("ppo",)  # by default, the config's learners


def test_a_dry_run_shows_what_would_be_added_and_writes_nothing(tmp_path, capsys):
    config = from_dict(_grid())
    FakeBench({"distance": undecided_forever, "energy": far_below})(
        from_dict({k: v for k, v in _grid().items() if k != "seeding"}), tmp_path)
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    bench = FakeBench({})
    assert seeding.run(config, tmp_path, bench=bench, dry_run=True) == 0
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")} == before
    assert "adds seeds 5, 6 to low-distance ppo (7 in all)" in capsys.readouterr().out
    planned, options = bench.calls[0]  # the bench's dry run prices the added trials
    assert options["dry_run"] and planned.seeds_of("low", "distance", "ppo") == tuple(range(7))


def test_the_rule_waits_for_a_finished_grid(tmp_path):
    config = from_dict(_grid())
    FakeBench({"distance": far_below, "energy": far_below})(config, tmp_path)
    (layout.run_dir(tmp_path, "low", "distance", "ppo", 3) / "metrics.json").unlink()
    step = seeding.next_round(config, tmp_path)
    assert step.unfinished == 1 and not step.added


def test_cell_seeds_extend_the_grids_seeds_in_the_plan_and_the_ceiling_check():
    config = from_dict(_grid(seeds=[0, 3, 7], optimise={"sweep": [], "ceiling": True},
                             learn={"steps": 4000, "eval_every": 2000,
                                    "cell_seeds": {"low-energy ppo": 6}}))
    assert config.seeds_of("low", "energy", "ppo") == (0, 3, 7, 1, 2, 4)
    assert config.seeds_of("low", "distance", "ppo") == (0, 3, 7)
    jobs = plan(config)
    seeds = {t: sorted(j.params["seed"] for j in jobs if j.kind == "learn" and j.task == t)
             for t in BFG}
    assert seeds == {"distance": [0, 3, 7], "energy": [0, 1, 2, 3, 4, 7]}
    checks = {j.task: j for j in jobs if j.kind == "ceiling-check"}
    assert checks["energy"].params["cell_seeds"] == {"ppo": 6}
    assert "cell_seeds" not in checks["distance"].params
    assert len(checks["energy"].deps) == 1 + 6
    assert config.to_dict()["learn"]["cell_seeds"] == {"low-energy ppo": 6}
    assert from_dict(config.to_dict()).learn.cell_seeds == config.learn.cell_seeds
    assert cell_key("high", "energy", "bgps:0.15") == "high-energy bgps:0.15"
    assert parse_cell_key("high-energy bgps:0.15") == ("high", "energy", "bgps:0.15")


def test_a_ceiling_check_runs_again_when_its_cells_get_more_seeds(tmp_path):
    config = from_dict(_grid(optimise={"sweep": [], "ceiling": True}))
    check = next(j for j in plan(config) if j.kind == "ceiling-check" and j.task == "distance")
    write_json(check.output(tmp_path), {"methods": ["ppo"]})
    assert check.done(tmp_path)
    more = config.with_added_seeds({"low-distance ppo": 7}, "seeds.json")
    again = next(j for j in plan(more) if j.kind == "ceiling-check" and j.task == "distance")
    assert not again.done(tmp_path)
    write_json(check.output(tmp_path), {"methods": ["ppo"], "cell_seeds": {"ppo": 7}})
    assert again.done(tmp_path)


def test_each_check_names_the_learning_cells_it_resampled(tmp_path):
    config = from_dict(_grid(methods=["bfg", "ppo", "bgps"],
                             learn={"steps": 4000, "eval_every": 2000,
                                    "action_ranges": [0.3, 0.15, 0.1]}))
    write_json(tmp_path / layout.BENCH_FILE, {"config": config.to_dict()})
    for task, value in BFG.items():
        write_json(layout.evaluation_path(tmp_path, "bfg", "low", task), {"return": value})
    for job in plan(config):
        if job.kind == "learn":
            write_json(job.output(tmp_path), {"final_return": 50.0 + job.params["seed"]})
    res = load_results(tmp_path)
    verdicts = {v.key: v for v in judge(build_table(res), config.problems,
                                        config.learn.action_ranges)}
    assert verdicts["1"].checks[0].cells == (("low", "distance", "bgps:0.15"),
                                             ("low", "distance", "bgps:0.1"))  # not BFG
    assert verdicts["2a"].checks[0].cells == (("low", "distance", "ppo"),)
    assert set(verdicts["3"].checks[0].cells) == {("low", "distance", f"bgps:{r:g}")
                                                  for r in (0.3, 0.15, 0.1)}


@pytest.mark.parametrize("changes, message", [
    ({"learn": {"cell_seeds": {"low-distance bfg": 8}}}, "'low-distance bfg' is not a learning"),
    ({"learn": {"cell_seeds": {"high-distance ppo": 8}}}, "'high-distance ppo' is not a"),
    ({"learn": {"cell_seeds": {"low-distance ppo": 5}}}, "learn.cell_seeds: low-distance ppo"),
    ({"learn": {"cell_seeds": [8]}}, "learn.cell_seeds: must be a table"),
    ({"seeding": {"max_seeds": 11}}, "seeding.max_seeds: must be an integer from 6 to 10"),
    ({"seeding": {"step": 0}}, "seeding.step"),
    ({"seeding": {"undecided": True}}, "unknown key 'seeding.undecided'"),
    ({"seeding": {"methods": ["sac"]}}, "seeding.methods: unknown entry 'sac'"),
    ({"seeding": {"methods": ["bfg"]}}, "seeding.methods: unknown entry 'bfg'"),
    ({"seeding": True}, "seeding: must be a table"),
    ({"seeds": 10, "seeding": {}}, "seeding: the grid already runs 10 seeds"),
    ({"methods": ["bfg"], "seeding": {}}, "seeding: the grid has no learning method"),
])
def test_bad_seed_settings_are_one_line_naming_the_key(changes, message):
    with pytest.raises(ConfigError, match="^<config>: ") as err:
        from_dict({**_grid(), **changes})
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_bad_seeding_section_exits_2_before_any_work(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('extends = "%s"\n[seeding]\nmax_seeds = 20\n' % (
        layout.Path(__file__).resolve().parents[1] / "configs" / "quick.toml"))
    assert main(["bench", str(path), "--out", str(tmp_path / "out"), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("swimbench: error: ") and "seeding.max_seeds" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "out").exists()


def test_a_damaged_seeds_file_is_named(tmp_path):
    config = from_dict(_grid())
    (tmp_path / layout.SEEDS_FILE).write_text('{"cells": {"low-distance sac": 7}}')
    with pytest.raises(ConfigError, match="seeds.json: 'low-distance sac' is not a learning"):
        layout.with_added_seeds(config, tmp_path)
    (tmp_path / layout.SEEDS_FILE).write_text('{"cells": {"low-distance ppo": 70000}}')
    with pytest.raises(ConfigError, match="low-distance ppo: the seed count must be"):
        layout.with_added_seeds(config, tmp_path)

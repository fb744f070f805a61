"""N-link swimmers in the bench, the report and the maps (issue 29): a config's ``links`` key,
its plan (three links exactly as without the key, every other count in its own sub-tree), the
refusals, ``configs/links.toml``, the report's section per link count, ``plot`` of a 2-D slice
and ``gait`` for N links."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from swimbench.bench.config import ConfigError, from_dict, load_config
from swimbench.bench.jobs import learn_config
from swimbench.bench.plan import plan, shares_population
from swimbench.cli import main
from swimbench.gaits import FourierGait, bfg
from swimbench.geometry import shape_grid, tabulate_connection, tabulate_curvature
from swimbench.model import make_swimmer
from swimbench.reports.markdown import links_markdown
from swimbench.reports.report import page_links, write_report
from swimbench.reports.results import load_links, load_results
from swimbench.reports.table import build_table

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
GRID = {"name": "grid", "swimmers": ["low"], "tasks": ["distance", "energy"], "seeds": 2,
        "methods": ["bfg", "optimal", "ppo", "bgps-tuned-optimal"],
        "optimise": {"harmonics": 3, "sweep": [1, 3], "ceiling": True},
        "learn": {"steps": 4096, "eval_every": 4096, "action_ranges": [0.15]}}


def _jobs(config) -> list[tuple]:
    return [(j.key, j.kind, j.swimmer, j.task, json.dumps(j.params, default=str), j.deps,
             str(j.output("R"))) for j in plan(config)]


def test_three_links_plan_as_without_the_key_and_other_counts_in_their_subtree(tmp_path):
    """links = [3, 4]: the three-link jobs are those of the config without the key (keys,
    params, outputs); the four-link ones are named -links4, write under links4/ (its optimiser
    files named as swimbench optimise names them), train and replay four links, and never share
    a population with three-link trials."""
    three = from_dict(GRID)
    both = from_dict({**GRID, "links": [4, 3]})
    assert three.links == (3,) and both.links == (3, 4)
    assert "links" not in three.to_dict() and from_dict(both.to_dict()).links == (3, 4)
    assert set(_jobs(three)) <= set(_jobs(both))
    four = [j for j in plan(both) if j.params.get("links") == 4]
    assert len(four) == len(plan(both)) - len(plan(three))
    assert all("-links4" in j.key.split(" ")[1] and str(j.output("R")).startswith("R/links4/")
               for j in four)
    outputs = {j.key: str(j.output("R")) for j in four}
    assert outputs["fourier low-distance-links4 h3"] == \
        "R/links4/optimise/fourier-low-distance-links4-h3.json"
    assert outputs["ceiling low-energy-links4"] == "R/links4/optimise/ceiling-low-energy-links4.json"
    assert outputs["learn low-distance-links4 ppo seed1"] == \
        "R/links4/runs/low-distance/ppo/seed1/metrics.json"
    job = next(j for j in four if j.key == "learn low-distance-links4 bgps-tuned-optimal:0.15 seed0")
    assert job.deps == ("fourier low-distance-links4 h3",)
    local, root = job.local(), job.root("R")
    assert str(root) == "R/links4" and local.links == 4 and "links_dir" not in local.params
    gait = FourierGait.from_phases([0.5, 0.5, 0.5], [0.0, 1.0, 2.0], name="optimal")
    (tmp_path / "optimise").mkdir()
    gait.save(tmp_path / "optimise" / "fourier-low-distance-links4-h3.json")
    config = learn_config(local, tmp_path)
    assert config.links == 4 and config.baseline_gait[0].n_joints == 3
    keys = {shares_population(j) for j in plan(both) if j.kind == "learn"}
    assert len(keys) == 2 * len({k[:-1] for k in keys})  # every group split by its link count


@pytest.mark.parametrize("links,culprit", [
    (7, "links: must be a link count from 3 to 6"), ([3, 3], "links: has repeated entries"),
    ("4", "links: must be a link count"), ([], "links: must be a non-empty list")])
def test_bad_link_counts_are_refused_naming_the_key(links, culprit):
    with pytest.raises(ConfigError, match=culprit):
        from_dict({**GRID, "links": links}, source="grid.toml")


def test_the_robustness_track_the_sensitivity_study_and_the_seeding_rule_are_three_link_only():
    """quick.toml has the first two sections: with another link count it is refused, naming the
    key; so is the seeding rule, and cells given more seeds."""
    data = tomllib.loads((CONFIGS / "quick.toml").read_text())
    with pytest.raises(ConfigError, match=r"links: the \[robustness\] section is for three"):
        from_dict({**data, "links": [3, 4]}, source="x.toml")
    data.pop("robustness")
    with pytest.raises(ConfigError, match=r"links: the \[sensitivity\] section is for three"):
        from_dict({**data, "links": 4}, source="x.toml")
    assert load_config(CONFIGS / "quick.toml").links == (3,)
    with pytest.raises(ConfigError, match=r"links: the \[seeding\] section is for three"):
        from_dict({**GRID, "seeding": {"max_seeds": 4}, "links": [3, 4]}, source="x.toml")
    with pytest.raises(ConfigError, match="links: learn.cell_seeds names three-link cells"):
        from_dict({**GRID, "learn": {**GRID["learn"], "cell_seeds": {"low-distance ppo": 3}},
                   "links": 4}, source="x.toml")


def test_the_links_config_validates_and_plans_every_count():
    """configs/links.toml: N = 3, 4, 5, both fluids and tasks, the issue's methods, 3 seeds at
    2.5 M steps; every count gets its optima, ceiling, gaits and trials."""
    config = load_config(CONFIGS / "links.toml")
    assert config.links == (3, 4, 5) and len(config.seeds) == 3
    assert config.learn.steps == 2_500_000 and config.optimise.harmonics == 3
    assert set(config.methods) == {"bfg", "optimal", "ppo-tuned", "bgps-tuned",
                                   "bgps-tuned-optimal"}
    jobs = plan(config)
    for n in (3, 4, 5):
        mine = [j for j in jobs if j.links == n]
        assert sum(j.kind == "ceiling" for j in mine) == 4
        assert sum(j.kind == "learn" for j in mine) == 4 * 3 * 3


def _three_link_folder(tmp_path) -> Path:
    """A results folder of a config without ``links``: BFG alone."""
    out = tmp_path / "three"
    config = from_dict({**GRID, "tasks": ["distance"], "methods": ["bfg"], "seeds": 1})
    (out / "evaluations").mkdir(parents=True)
    (out / "evaluations/bfg-low-distance.json").write_text(json.dumps({"return": 100.0}))
    (out / "bench.json").write_text(json.dumps({"config": config.to_dict()}))
    return out


def test_the_report_shows_each_count_as_percent_of_its_own_ceiling(tmp_path):
    """A results folder of links [3, 4]: the report reads each count's sub-tree, and its
    Markdown section gives every method's return as % of its own count's ceiling and the
    optimiser's wall times ('not run' where no file is)."""
    config = from_dict({**GRID, "tasks": ["distance"], "methods": ["bfg", "optimal", "ppo"],
                        "seeds": 1, "links": [3, 4]})
    out = tmp_path / "results"
    files = {"evaluations/bfg-low-distance.json": {"return": 100.0},
             "evaluations/optimal-low-distance.json": {"return": 300.0},
             "optimise/fourier-low-distance-h3.json": {"return": 300.0, "gait": bfg().to_dict(),
                                                       "ipopt": {"elapsed_s": 7.0}},
             "optimise/ceiling-low-distance.json": {"return": 400.0,
                                                    "ipopt": {"wall_time_s": 12.0}},
             "links4/evaluations/bfg-low-distance.json": {"return": 200.0},
             "links4/optimise/ceiling-low-distance-links4.json": {"return": 800.0,
                                                                  "ipopt": {"wall_time_s": 30.0}},
             "links4/runs/low-distance/ppo/seed0/metrics.json": {"final_return": 80.0,
                                                                  "last_mean_return": 70.0},
             "bench.json": {"config": config.to_dict()}}
    for name, data in files.items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_text(json.dumps(data))
    per = load_links(load_results(out))
    assert sorted(per) == [3, 4] and per[4].ceiling_return("low", "distance") == 800.0
    text = links_markdown(per)
    assert "| 3 | 25 % | 75 % | not run | 400.00 | 7 | 12 |" in text
    assert "| 4 | 25 % | not run | 10 % | 800.00 | not run | 30 |" in text
    md = tmp_path / "results.md"
    write_report(out, None, markdown=md)
    page = md.read_text()
    # the question of the grid first, then the three-link table under its own heading
    assert page.index(text) < page.index("## Table 1 (three links)\n\nReturns are")
    # the PDF's page: % of each count's ceiling against N, the optimiser's wall time below
    res = load_results(out)
    fig = page_links(res, build_table(res))
    top, bottom = fig.axes[0], fig.axes[1]
    curves = {c.get_label(): c.lines[0].get_xydata().tolist() for c in top.containers}
    assert curves == {"BFG": [[3, 25], [4, 25]], "Optimal-3": [[3, 75]], "PPO": [[4, 10]]}
    assert [line.get_ydata()[0] for line in top.get_lines() if line.get_label() == "ceiling"] \
        == [100]
    times = {line.get_label(): line.get_xydata().tolist() for line in bottom.get_lines()}
    assert times == {"Fourier-3 search": [[3, 7]], "ceiling solves": [[3, 12], [4, 30]]}
    three = load_results(_three_link_folder(tmp_path))
    assert page_links(three, build_table(three)) is None


def test_maps_of_an_n_link_swimmer_are_its_2d_slices(tmp_path, capsys):
    """The tabulated slice is the swimmer's own curvature and connection columns at those
    shapes (the other joints at 0); plot draws it; a pair outside the swimmer is refused in one
    line, before any drawing."""
    swimmer = make_swimmer("high", n_links=4)
    a1, a2 = shape_grid(1.0, 5)
    shapes = np.zeros((a1.size, 3))
    shapes[:, 0], shapes[:, 2] = a1.ravel(), a2.ravel()
    np.testing.assert_array_equal(tabulate_curvature(swimmer, a1, a2, (0, 2)).reshape(-1, 3),
                                  swimmer.curvature(shapes, (0, 2)))
    np.testing.assert_array_equal(tabulate_connection(swimmer, a1, a2, (0, 2)).reshape(-1, 3, 2),
                                  swimmer.connection(shapes)[..., [0, 2]])
    assert main(["plot", "curvature", "--links", "4", "--joints", "1", "3", "--swimmer", "high",
                 "-o", str(tmp_path / "slice.png"), "--dpi", "20"]) == 0
    assert (tmp_path / "slice.png").stat().st_size > 0
    capsys.readouterr()
    assert main(["plot", "curvature", "--links", "4", "--joints", "2", "4",
                 "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--joints 2 4" in err[0] and "1 to 3" in err[0]
    assert not (tmp_path / "x.png").exists()


def test_gait_writes_an_n_link_gait_and_counts_its_joints(tmp_path, capsys):
    """gait --links 5 --amplitude 0.6 is the five-link serpenoid; amplitudes not one per joint
    are refused in one line."""
    out = tmp_path / "wave.json"
    assert main(["gait", "--links", "5", "--amplitude", "0.6", "-o", str(out)]) == 0
    gait = FourierGait.load(out)
    np.testing.assert_allclose(gait.a, bfg(5).a, atol=1e-15)
    np.testing.assert_allclose(gait.b, bfg(5).b, atol=1e-15)
    np.testing.assert_allclose(gait.c0, 0.0, atol=1e-15)
    assert "(5 links)" in capsys.readouterr().out
    assert main(["gait", "--links", "4", "--amplitude", "0.6", "0.5", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--amplitude: 2 value(s)" in err[0] and "3 joints" in err[0]


def test_the_estimate_times_each_link_count_apart():
    """A learner's speed class carries its link count (three as before), and its warm-up is its
    learner's."""
    from swimbench.bench.estimate import _learner_kind, _warm_up

    both = from_dict({**GRID, "methods": ["ppo", "phase-ddpg"], "links": [3, 5]})
    kinds = {(j.links, _learner_kind(j, 32)) for j in plan(both) if j.kind == "learn"}
    assert kinds == {(3, "ppo-population"), (3, "phase-ddpg-population"),
                     (5, "ppo-links5-population"), (5, "phase-ddpg-links5-population")}
    assert _warm_up("phase-ddpg-links5-population") == _warm_up("phase-ddpg-population") > 0

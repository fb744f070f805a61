"""swimbench score: any controller beside the published table, and its refusals (one line,
exit 2, nothing written) for what cannot be scored correctly."""

import json
from pathlib import Path

import pytest

import swimbench
from swimbench.cli import main
from swimbench.evaluation import run_episode
from swimbench.gaits import GaitPolicy, bfg

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED = ROOT / "published" / "paper"
RUN = PUBLISHED / "runs" / "low-distance" / "bgps-r0.15" / "seed0"


def half_bfg(obs):
    """A test controller: half of BFG's secant velocity."""
    return 0.5 * GaitPolicy(bfg())(obs)


def test_score_bfg_against_the_table():
    result = swimbench.score("bfg", "low", "distance", results=PUBLISHED)
    (row,) = result["problems"]
    cells = {c["method"]: c for c in json.loads((PUBLISHED / "report-table1.json").read_text())
             ["cells"] if (c["swimmer"], c["task"]) == ("low", "distance")}
    assert row["return"] == pytest.approx(cells["bfg"]["mean"], abs=1e-9)
    assert row["x_bfg"] == pytest.approx(1.0)
    assert row["pct_ceiling"] == pytest.approx(cells["bfg"]["pct_ceiling"])
    optimal = cells["optimal"]["mean"]
    assert row["pct_optimal"] == pytest.approx(100 * cells["bfg"]["mean"] / optimal)
    above = [c for c in cells.values() if c["mean"] is not None and c["mean"] > row["return"]]
    assert row["rank"] == 1 + len(above) and row["of"] == 1 + sum(
        c["mean"] is not None for c in cells.values())
    assert row["next_above"] == min(above, key=lambda c: c["mean"])["label"]


def test_a_run_folder_scores_its_own_problem_as_recorded():
    result = swimbench.score(str(RUN), results=PUBLISHED)
    (row,) = result["problems"]
    metrics = json.loads((RUN / "metrics.json").read_text())
    assert (row["swimmer"], row["task"]) == ("low", "distance")
    assert row["return"] == metrics["final_return"]


def test_a_callable_and_all_four_problems(capsys):
    result = swimbench.score(f"{__name__}:half_bfg", results=PUBLISHED)
    assert [(r["swimmer"], r["task"]) for r in result["problems"]] == [
        ("low", "distance"), ("low", "energy"), ("high", "distance"), ("high", "energy")]
    expected = run_episode(half_bfg, "high", "energy")["return"]
    assert result["problems"][3]["return"] == expected
    assert main(["score", "bfg", "--swimmer", "high", "--task", "energy", "--results",
                 str(PUBLISHED)]) == 0
    assert "x BFG" in capsys.readouterr().out


def test_a_policy_zip_with_its_wrapper(tmp_path):
    """A BGPS zip alone needs its baseline and range; given them it replays as its run did."""
    zipped = tmp_path / "policy.zip"
    zipped.write_bytes((RUN / "policy.zip").read_bytes())
    result = swimbench.score(str(zipped), "low", "distance", results=PUBLISHED, method="bgps",
                             baseline="bfg", action_range=0.15)
    metrics = json.loads((RUN / "metrics.json").read_text())
    assert result["problems"][0]["return"] == metrics["final_return"]


REFUSED = {
    "no such target": (["nothing.json"], "nothing.json: no such gait file"),
    "a run's own zip": ([str(RUN / "policy.zip")], "belongs to the run folder"),
    "a zip without its method": (["{zip}"], "needs the method whose wrapper plays it"),
    "a residual zip without its baseline": (["{zip}", "--method", "bgps"],
                                            "give its --baseline and --action-range"),
    "a run folder on another problem": ([str(RUN), "--swimmer", "high"],
                                        "it is scored on its own problem"),
    "no table to compare with": (["bfg", "--results", "{tmp}"], "no report-table1.json"),
    "an unknown callable": (["nosuchmodule:f"], "nosuchmodule:f: cannot import it"),
    "--method for a gait": (["bfg", "--method", "ppo"], "applies to an SB3 policy zip only"),
}


@pytest.mark.parametrize("case", list(REFUSED))
def test_refusals_are_one_line(case, tmp_path, capsys):
    zipped = tmp_path / "policy.zip"
    zipped.write_bytes((RUN / "policy.zip").read_bytes())
    args, culprit = REFUSED[case]
    args = [a.format(zip=zipped, tmp=tmp_path) for a in args]
    assert main(["score", *args, "--json", str(tmp_path / "out.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and culprit in err, err
    assert not (tmp_path / "out.json").exists()


def test_robustness_plays_the_results_directory_track(tmp_path):
    """--robustness: the controller plays every setting of the directory's robustness track on
    its held-out seeds (the nominal setting once), as the track's own jobs play them."""
    from swimbench.bench.config import from_dict
    from swimbench.bench.runner import open_results

    config = from_dict({"name": "t", "swimmers": ["low"], "tasks": ["distance"], "seeds": 1,
                        "methods": ["bfg"], "optimise": {"sweep": [], "ceiling": False},
                        "learn": {"steps": 2048, "eval_every": 2048},
                        "robustness": {"perturbations": ["shove"], "levels": [0.5],
                                       "episodes": 2, "first_seed": 100, "steps": 50,
                                       "controllers": ["bfg"], "mpc_horizon": 2, "learners": [],
                                       "dr_level": 0.25}})
    open_results(config, tmp_path)
    result = swimbench.score("bfg", "low", "distance", results=tmp_path, robustness=True,
                             references=False)
    (row,) = result["problems"]
    settings = {s["setting"]: s for s in row["robustness"]}
    assert set(settings) == {"nominal", "shove-0.5"} and settings["nominal"]["episodes"] == 1
    expected = [run_episode(GaitPolicy(bfg()), "low", "distance", seed=s, max_steps=50,
                            perturbation={"shove": 0.5})["return"] for s in (100, 101)]
    assert settings["shove-0.5"]["mean"] == pytest.approx(sum(expected) / 2)

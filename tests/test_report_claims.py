"""The further claims (swimbench.reports.claims) on constructed runs whose answer is known."""

import json
import math

import numpy as np
import pytest

from swimbench.bench.config import from_dict
from swimbench.gaits import FourierGait, GaitPolicy, bfg
from swimbench.protocol import ALPHA0, DT, EPISODE_STEPS
from swimbench.reports import claims
from swimbench.reports.results import Results, Trial
from swimbench.reports.table import build_table
from swimbench.reports.verdicts import conclude


def _run(folder, returns, actions=None, final=None):
    """A finished run folder: curve.csv with one evaluation per 2048 steps, and actions.json."""
    folder.mkdir(parents=True)
    with open(folder / "curve.csv", "w") as fh:
        fh.write("steps,wall_time_s,return,distance_m,penalty\n")
        for k, r in enumerate(returns):
            fh.write(f"{2048 * k},0,{r},0,0\n")
    if actions is not None:
        (folder / "actions.json").write_text(json.dumps({"actions": np.asarray(actions).tolist()}))
    return {"final_return": float(returns[-1] if final is None else final)}


def _results(tmp_path, curves: dict, optimal: float = 290.0) -> Results:
    """low-Re distance; BFG 100; Optimal-3 ``optimal``; ``curves``: method -> list of returns per
    seed (the last is the final return)."""
    config = from_dict({"swimmers": ["low"], "tasks": ["distance"], "seeds": 2,
                        "methods": ["bfg", "optimal", "ppo", "phase-ddpg", "bgps"],
                        "learn": {"action_ranges": [0.3, 0.1]}})
    res = Results(out=tmp_path, config=config, bench={})
    res.evaluations[("bfg", "low", "distance")] = {"return": 100.0}
    res.evaluations[("optimal", "low", "distance")] = {"return": optimal}
    for method, per_seed in curves.items():
        res.trials[("low", "distance", method)] = [
            Trial(seed, tmp_path / method / f"seed{seed}",
                  _run(tmp_path / method / f"seed{seed}", returns))
            for seed, returns in enumerate(per_seed)]
    return res


STEADY = [100.0] * 5 + [150.0] * 12
SWINGING = [100.0] * 5 + [50.0, 130.0] * 6
NEVER = [20.0 + k for k in range(17)]


def test_best_among_the_papers_methods_but_not_among_all(tmp_path):
    res = _results(tmp_path, {"ppo": [NEVER, NEVER], "phase-ddpg": [NEVER, NEVER],
                              "bgps:0.3": [SWINGING, SWINGING],
                              "bgps:0.1": [STEADY, STEADY[:-1] + [152.0]]})
    cells = build_table(res)
    paper = claims.best_among(cells, res.config.problems, everyone=False)
    everyone = claims.best_among(cells, res.config.problems, everyone=True)
    assert paper.status == "reproduced" and "BGPS (0.1)" in paper.lines[0]
    assert everyone.status == "not reproduced" and "Optimal-3" in everyone.lines[0]


def test_convergence_claim_reads_the_curves(tmp_path):
    held = claims.convergence(_results(tmp_path / "a", {"bgps:0.1": [STEADY, STEADY],
                                                        "bgps:0.3": [SWINGING, SWINGING]}),
                              [("low", "distance")], (0.3, 0.1))
    assert held.status == "reproduced" and "converged 100% vs 0%" in held.lines[0]
    reversed_ = claims.convergence(_results(tmp_path / "b", {"bgps:0.3": [STEADY, STEADY],
                                                             "bgps:0.1": [SWINGING, SWINGING]}),
                                   [("low", "distance")], (0.3, 0.1))
    assert reversed_.status == "not reproduced"


def test_speed_counts_steps_to_beat_bfg_and_never(tmp_path):
    res = _results(tmp_path, {"bgps:0.1": [STEADY, STEADY], "ppo": [NEVER, NEVER],
                              "phase-ddpg": [[100.0] * 10 + [106.0] * 7] * 2})
    v = claims.speed(res, res.config.problems, (0.3, 0.1))
    assert v.status == "reproduced"
    assert "BGPS r<=0.2 10,240" in v.lines[0] and "PPO never" in v.lines[0]
    assert "phase-DDPG 20,480" in v.lines[0]
    assert claims.steps_to_reach({"steps": np.array([0, 5]), "return": np.array([1.0, 2.0])},
                                 3.0) == math.inf


def test_first_harmonic_recovers_bfg():
    gait = bfg()
    alpha = gait(np.arange(1001) * DT)
    amplitude, phase, explained = claims.first_harmonic(alpha, gait.omega)
    np.testing.assert_allclose(amplitude, [0.6, 0.6], atol=1e-9)
    assert phase[1] - phase[0] == pytest.approx(1.0, abs=1e-9)
    assert explained == pytest.approx(1.0)


def _bgps_run(tmp_path, gait: FourierGait) -> Results:
    res = _results(tmp_path, {})
    folder = tmp_path / "bgps" / "seed0"
    metrics = _run(folder, STEADY, actions=GaitPolicy(gait).actions(1000))
    res.trials[("low", "distance", "bgps:0.1")] = [Trial(0, folder, metrics)]
    return res


def test_figure4_claim_measures_the_best_runs_gait(tmp_path):
    g = bfg()
    bigger = FourierGait(c0=np.array(ALPHA0) - 1.1 * g.a[:, 0], a=1.1 * g.a, b=1.1 * g.b,
                         omega=g.omega)
    res = _bgps_run(tmp_path / "shifted", bigger)
    v = claims.figure4(res, build_table(res))
    assert v.status == "reproduced" and "0.660, 0.660" in v.lines[1]
    same = _bgps_run(tmp_path / "same", g)
    v = claims.figure4(same, build_table(same))
    assert v.status == "not reproduced" and "not shifted" in v.lines[1]


def test_geometric_claim_compares_the_optimal_loops(tmp_path):
    res = _results(tmp_path, {})
    res.config = from_dict({"swimmers": ["low", "high"], "tasks": ["distance"], "seeds": 1,
                            "methods": ["bfg", "optimal"]})
    wide, narrow = bfg(), FourierGait(c0=[0.3, 0.3242], a=[[0.3], [0.0]], b=[[0.0], [0.0]],
                                      omega=1.0)
    res.fourier[("low", "distance", 3)] = {"gait": wide.to_dict()}
    res.fourier[("high", "distance", 3)] = {"gait": narrow.to_dict()}
    v = claims.geometric_range(res)
    assert v.status == "reproduced" and "low Re 1.200 rad vs high Re 0.300 rad" in v.lines[0]
    res.fourier[("low", "distance", 3)], res.fourier[("high", "distance", 3)] = (
        res.fourier[("high", "distance", 3)], res.fourier[("low", "distance", 3)])
    assert claims.geometric_range(res).status == "not reproduced"
    # two loops that both sweep the joint limit's range, apart by less than SAME_RANGE, are a tie
    edge = FourierGait(c0=[0.0, 0.3242], a=[[1.0], [0.0]], b=[[0.0], [0.0]], omega=1.0)
    res.fourier[("low", "distance", 3)] = {"gait": edge.to_dict()}
    res.fourier[("high", "distance", 3)] = {"gait": FourierGait(
        c0=[0.0, 0.3242], a=[[1.0 - claims.SAME_RANGE / 2], [0.0]], b=[[0.0], [0.0]],
        omega=1.0).to_dict()}
    v = claims.geometric_range(res)
    assert v.status == "not reproduced" and "the same (within 0.001 rad)" in v.lines[0]


def test_a_loop_slower_than_the_episode_is_measured_where_the_episode_plays_it():
    # a period of 160 s: the episode's 40 s play a quarter of it, alpha_1 = 0.8 sin(omega t)
    # from 0 to 0.8 rad; the whole period would span 1.6 rad
    slow = FourierGait(c0=[0.0, 0.0], a=[[0.0], [0.0]], b=[[0.8], [0.0]],
                       omega=2 * math.pi / 160.0)
    assert claims.loop_range(slow) == pytest.approx((0.8 + 0.0) / 2, rel=1e-9)
    assert claims.loop_range(slow, horizon=160.0) == pytest.approx((1.6 + 0.0) / 2, rel=1e-5)
    assert DT * EPISODE_STEPS == 40.0


def test_a_verdict_counts_the_problems_where_it_holds():
    """conclude: reproduced only if it holds in every problem judged, and always says in how
    many of them it holds (the sensitivity page's k/n)."""
    no = conclude("c", ["a", "b"], [True, False], [])
    assert (no.status, no.held, no.lines[-1]) == ("not reproduced", (1, 2),
                                                   "holds in 1 of 2 problems judged")
    partial = conclude("c", ["a"], [True], ["high-energy ppo"])
    assert (partial.status, partial.held) == ("cannot be judged", (1, 1))
    assert conclude("c", ["a", "b"], [True, True], []).status == "reproduced"
    numpy = conclude("c", ["a", "b"], [np.bool_(True), np.float64(3.0) > 2.0], [])
    assert json.loads(json.dumps(numpy.held)) == [2, 2]  # the report writes it as JSON

"""The training loop and ``swimbench learn``: the run folder's files, replay, determinism, resume
after a real kill, BGPS starting at its baseline, and bad input."""

import csv
import json
import signal
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from swimbench.cli import main
from swimbench.dynamics import episode_return, rollout
from swimbench.evaluation import run_episode
from swimbench.gaits import FourierGait, GaitPolicy, bfg
from swimbench.io import cpu_model
from swimbench.model import make_swimmer
from swimbench.rl.runs import load_run_policy, run_state
from swimbench.rl.train import LearnConfig, evaluation_points, train

import single_runs

#: The short PPO run shared by several tests: 4 updates, an evaluation after each. Its Fourier
#: optimum folder is set per session to an empty one, whatever results/ holds.
SHORT = dict(method="ppo", swimmer="low", task="distance", steps=8192, eval_every=2048)


def read_curve(run: Path) -> list[dict]:
    with open(run / "curve.csv") as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


@pytest.fixture(scope="module", autouse=True)
def no_optimum(tmp_path_factory):
    SHORT["optimum_dir"] = str(tmp_path_factory.mktemp("no-optimum"))


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory) -> tuple[Path, dict]:
    run = tmp_path_factory.mktemp("learn") / "ppo"
    return run, train(LearnConfig(**SHORT), run, progress=False)


def test_run_folder_files(ppo_run):
    run, metrics = ppo_run
    assert run_state(run) == "finished"
    assert sorted(p.name for p in run.iterdir()) == [
        "actions.json", "config.json", "curve.csv", "metrics.json", "policy.zip"]
    curve = read_curve(run)
    assert list(curve[0]) == ["steps", "wall_time_s", "return", "distance_m", "penalty"]
    assert [row["steps"] for row in curve] == [0, 2048, 4096, 6144, 8192]
    assert all(a["wall_time_s"] <= b["wall_time_s"] for a, b in zip(curve, curve[1:]))
    assert metrics["final_return"] == curve[-1]["return"]
    assert metrics["final_distance_m"] == curve[-1]["distance_m"]
    assert metrics["best_return"] == max(row["return"] for row in curve)
    assert metrics["last_mean_return"] == pytest.approx(np.mean([r["return"] for r in curve[-10:]]))
    assert metrics["last_mean_evaluations"] == min(10, len(curve))
    bfg_return = run_episode(GaitPolicy(bfg()), "low", "distance")["return"]
    assert metrics["bfg_return"] == bfg_return
    assert metrics["ratio_to_bfg"] == pytest.approx(metrics["final_return"] / bfg_return)
    assert metrics["optimal_return"] is None and metrics["ratio_to_optimal"] is None
    assert metrics["steps"] == 8192 and metrics["n_evaluations"] == 5
    assert metrics["steps_per_second"] == pytest.approx(8192 / metrics["wall_time_s"])
    assert metrics["config"]["n_envs"] == 2 and metrics["config"]["action_range"] is None
    assert metrics["hyperparameters"]["n_epochs"] == 10  # what the model ran with
    assert metrics["hyperparameters"]["n_steps"] * metrics["hyperparameters"]["n_envs"] == 2048
    assert metrics["versions"]["stable-baselines3"] != "not installed"
    assert json.loads((run / "metrics.json").read_text()) == metrics


def test_actions_replay_to_their_return(ppo_run):
    """actions.json (the ceiling's warm start) replays open loop to its recorded return."""
    run, metrics = ppo_run
    saved = json.loads((run / "actions.json").read_text())
    actions = np.array(saved["actions"])
    assert actions.shape == (1000, 2)
    replay = rollout(make_swimmer("low"), actions)
    score = episode_return(replay["dx"], replay["applied"], fluid="low", task="distance")
    assert score["return"] == pytest.approx(saved["return"], rel=1e-12)
    assert saved["return"] == metrics["final_return"]


def test_evaluate_replays_the_saved_policy(ppo_run, tmp_path):
    run, metrics = ppo_run
    policy, swimmer, task = load_run_policy(run)
    assert (swimmer, task) == ("low", "distance")
    assert run_episode(policy, swimmer, task)["return"] == metrics["final_return"]
    out = tmp_path / "eval.json"
    assert main(["evaluate", str(run), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["return"] == metrics["final_return"]


def test_finished_run_is_not_retrained(ppo_run):
    run, metrics = ppo_run
    stamp = (run / "metrics.json").stat().st_mtime_ns
    start = time.perf_counter()
    assert train(LearnConfig(**SHORT), run, progress=False) == metrics
    assert time.perf_counter() - start < 1.0
    assert (run / "metrics.json").stat().st_mtime_ns == stamp
    with pytest.raises(ValueError, match="seed"):
        train(LearnConfig(**{**SHORT, "seed": 1}), run)


def test_same_seed_same_curve(ppo_run, tmp_path):
    run, _ = ppo_run
    train(LearnConfig(**SHORT), tmp_path / "again", progress=False)
    first, second = read_curve(run), read_curve(tmp_path / "again")
    for a, b in zip(first, second, strict=True):
        assert (a["steps"], a["return"], a["distance_m"], a["penalty"]) == \
               (b["steps"], b["return"], b["distance_m"], b["penalty"])


def test_resume_after_kill(ppo_run, tmp_path):
    """Kill a real ``swimbench learn`` process after its first checkpoint, resume it, and get the
    complete curve of the uninterrupted run: same rows, none missing, none repeated."""
    reference, _ = ppo_run
    run = tmp_path / "killed"
    args = ["learn", "--method", "ppo", "--steps", "8192", "--eval-every", "2048",
            "--optimum-dir", SHORT["optimum_dir"], "--out", str(run), "--no-progress"]
    command = [sys.executable, "-m", "swimbench.cli", *args]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    latest = run / "checkpoint" / "latest.json"
    deadline = time.monotonic() + 120
    while not latest.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
    assert run_state(run) == "partial" and not (run / "metrics.json").exists()
    assert main(args) == 2  # no silent restart over a partial run
    metrics = train(LearnConfig(**SHORT), run, resume=True, progress=False)
    resumed, expected = read_curve(run), read_curve(reference)
    assert [row["steps"] for row in resumed] == [0, 2048, 4096, 6144, 8192]
    assert [row["return"] for row in resumed] == [row["return"] for row in expected]
    assert metrics["final_return"] == expected[-1]["return"]
    assert run_state(run) == "finished" and not (run / "checkpoint").exists()


def test_bgps_starts_at_its_baseline(tmp_path):
    """The untrained residual is ~0, so the step-0 evaluation is the baseline gait's return
    (within 2 %, far inside the 20 % BGPS gains the paper reports), for BFG and for a gait file."""
    # c0 puts alpha(0) at the protocol's alpha0, as a playable gait must
    c0 = [0.6 - 0.5, 0.6 * np.cos(1.0) - 0.5 * np.cos(1.2)]
    gait = FourierGait(c0=c0, a=[[0.5], [0.5 * np.cos(1.2)]],
                       b=[[0.0], [-0.5 * np.sin(1.2)]], omega=1.0, name="test-gait")
    gait_file = tmp_path / "fourier-low-distance-h1.json"
    gait.save(gait_file)
    for baseline, policy in (("bfg", GaitPolicy(bfg())), (str(gait_file), GaitPolicy(gait))):
        config = LearnConfig("bgps", "low", "distance", steps=2048, eval_every=2048,
                             action_range=0.15, baseline=baseline)
        run = tmp_path / config.run_name()
        metrics = train(config, run, progress=False)
        start = read_curve(run)[0]
        expected = run_episode(policy, "low", "distance")["return"]
        assert start["steps"] == 0
        assert start["return"] == pytest.approx(expected, rel=0.02)
        assert metrics["config"]["baseline_name"] == Path(baseline).stem
        policy_back, _, _ = load_run_policy(run)
        assert run_episode(policy_back, "low", "distance")["return"] == metrics["final_return"]
    assert config.run_name() == "bgps-low-distance-r0.15-fourier-low-distance-h1-s0"
    assert json.loads((run / "baseline.json").read_text())["name"] == "test-gait"


def test_optimum_ratio(tmp_path):
    """With a Fourier optimum file for the problem, the metrics compare to it."""
    optimum = tmp_path / "optimise"
    optimum.mkdir()
    bfg().save(optimum / "fourier-high-energy-h3.json")
    config = LearnConfig("ppo", "high", "energy", steps=2048, eval_every=2048,
                         optimum_dir=str(optimum))
    metrics = train(config, tmp_path / "run", progress=False)
    assert metrics["optimal_return"] == metrics["bfg_return"]
    assert metrics["ratio_to_optimal"] == pytest.approx(metrics["final_return"]
                                                        / metrics["bfg_return"])


def test_phase_ddpg_run(tmp_path, monkeypatch):
    """phase-DDPG through the same loop: files, replay, and an interrupted run resumed in
    process lands on the uninterrupted run's curve."""
    from swimbench.rl.phase_ddpg import PhaseDDPGArgs, PhaseDDPGPopulation

    config = LearnConfig("phase-ddpg", "low", "distance", steps=2048, eval_every=1024)
    whole = train(config, tmp_path / "whole", progress=False)
    assert (tmp_path / "whole" / "policy.pt").is_file()
    policy, _, _ = load_run_policy(tmp_path / "whole")
    assert run_episode(policy, "low", "distance")["return"] == whole["final_return"]
    assert whole["hyperparameters"] == asdict(PhaseDDPGArgs())  # the arguments it ran with

    original = PhaseDDPGPopulation.learn  # a lone trial trains as a population of one

    def learn_then_die(self, steps):
        if self.num_timesteps[0] >= 1040:  # past the checkpoint at 1040 steps (26 x 40)
            raise KeyboardInterrupt
        original(self, steps)

    monkeypatch.setattr(PhaseDDPGPopulation, "learn", learn_then_die)
    with pytest.raises(KeyboardInterrupt):
        train(config, tmp_path / "cut", progress=False)
    monkeypatch.setattr(PhaseDDPGPopulation, "learn", original)
    assert read_curve(tmp_path / "cut")[-1]["steps"] == 1040
    assert run_state(tmp_path / "cut") == "partial"
    train(config, tmp_path / "cut", resume=True, progress=False)

    def without_times(run):
        return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in read_curve(run)]

    assert without_times(tmp_path / "cut") == without_times(tmp_path / "whole")


@pytest.mark.parametrize("name", list(single_runs.TRIALS))
def test_single_trials_train_as_recorded(name, tmp_path):
    """A short single trial (tests/single_runs.py: PPO and BGPS at both settings, other widths,
    every PPO override, domain randomisation, variants, phase-DDPG) gives the curve, final return
    and final actions that the code of commit f0821ac gave it, where a lone trial trained through
    FastPPO's own update or PhaseDDPG's own learn loop, not through a population of one: to the
    bit, on a CPU of the model that made the record."""
    record = json.loads(single_runs.RECORD.read_text())
    if cpu_model() != record["cpu"]:
        pytest.skip(f"recorded on {record['cpu']}; float sums may round otherwise on "
                    f"{cpu_model()} (docs/reproducibility.md)")
    assert single_runs.train_trial(name, tmp_path) == record["trials"][name]


def test_evaluation_points():
    points = evaluation_points(2_500_000, 25_000, 2048)
    assert len(points) == 100 and points[0] == 26_624 and points[-1] == 2_500_608
    assert all(p % 2048 == 0 for p in points)
    assert evaluation_points(4096, 2048, 16) == [2048, 4096]
    assert evaluation_points(5000, 2048, 1000) == [3000, 5000]


def one_line_error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("swimbench: error: "), err
    return err


@pytest.mark.parametrize("argv, message", [
    (["--method", "ddpg"], "unknown method 'ddpg'"),
    (["--method", "bgps", "--action-range", "0"], "must be a positive number, at most 0.6"),
    (["--method", "bgps", "--action-range", "-0.15"], "must be a positive number, at most 0.6"),
    (["--method", "ppo", "--steps", "1000"], "below one evaluation interval"),
    (["--method", "ppo", "--steps", "4096", "--eval-every", "5000"], "below one evaluation"),
    (["--method", "bgps", "--baseline", "no-such-gait.json"], "gait file not found"),
    (["--method", "ppo", "--action-range", "0.1"], "applies to --method bgps or bgps-tuned only"),
    (["--method", "sac", "--baseline", "bfg"], "applies to --method bgps or bgps-tuned only"),
    (["--method", "ppo", "--n-envs", "3"], "must divide 2048"),
    (["--method", "ppo-tuned", "--n-envs", "3"], "must divide 4096"),
    (["--method", "td3", "--n-envs", "2"], "steps one swimmer"),
])
def test_bad_input(capsys, tmp_path, argv, message):
    assert message in one_line_error(capsys, ["learn", *argv, "--out", str(tmp_path / "run")])
    assert not (tmp_path / "run").exists()


def test_bad_baseline_file_and_resume(capsys, tmp_path):
    not_a_gait = tmp_path / "notes.json"
    not_a_gait.write_text('{"gait": "bfg"}')
    assert "not a gait" in one_line_error(
        capsys, ["learn", "--method", "bgps", "--baseline", str(not_a_gait)])
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no checkpoint to resume from" in one_line_error(
        capsys, ["learn", "--method", "ppo", "--resume", "--out", str(empty)])
    assert "not a finished training run" in one_line_error(capsys, ["evaluate", str(empty)])


def test_a_trial_cut_off_after_its_final_checkpoint_finishes_on_resume(tmp_path):
    """A kept final checkpoint with no metrics.json (a kill between the two): --resume replays
    the final policy and finishes the run, with the uninterrupted run's metrics and curve."""
    config = LearnConfig(**{**SHORT, "steps": 4096})
    run = tmp_path / "run"
    whole = train(config, run, progress=False, keep_final=True)
    curve = (run / "curve.csv").read_text()
    (run / "metrics.json").unlink()
    assert run_state(run) == "partial"
    again = train(config, run, resume=True, progress=False, keep_final=True)
    assert (run / "curve.csv").read_text() == curve
    for key in ("final_return", "steps", "n_evaluations", "best_return", "config"):
        assert again[key] == whole[key], key
    assert run_state(run) == "finished"

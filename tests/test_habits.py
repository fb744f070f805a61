"""The habits users bring from Gymnasium, SB3 and the RL Zoo: gait files written by hand, the
command line's conventions, and files whose record a flag must not silently override (the
refusals are in tests/test_reliability.py's table)."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from swimbench.cli import EXAMPLES, build_parser, main
from swimbench.evaluation import run_episode
from swimbench.gaits import FourierGait, GaitPolicy, bfg, load_gait
from swimbench.protocol import ALPHA0

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED = ROOT / "published" / "paper"


def test_every_gait_example_of_the_docs_plays_as_written(tmp_path, capsys):
    blocks = re.findall(r"```json\n(.*?)```", (ROOT / "docs" / "gaits.md").read_text(), re.S)
    assert len(blocks) == 3
    for k, block in enumerate(blocks):
        path = tmp_path / f"example{k}.json"
        path.write_text(block)
        gait = load_gait(path)
        assert np.allclose(gait(0.0), ALPHA0, atol=1e-12)
        assert main(["evaluate", str(path)]) == 0
    out = capsys.readouterr().out
    assert "return 111.05" in out.splitlines()[0]  # the first example is BFG


def test_a_gait_from_amplitudes_and_phases(tmp_path, capsys):
    assert main(["gait", "--amplitude", "0.6", "0.6", "--phase", "0", "1", "-o",
                 str(tmp_path / "g.json")]) == 0
    gait = FourierGait.load(tmp_path / "g.json")
    reference = bfg()
    assert np.array_equal(gait.c0, reference.c0) and np.allclose(gait.a, reference.a)
    assert np.allclose(gait.b, reference.b, atol=1e-15)
    assert "c0 = (0, 0)" in capsys.readouterr().out


def test_c0_left_out_is_chosen_to_start_at_alpha0():
    gait = FourierGait.from_dict({"type": "fourier", "omega": 2.0, "a": [[0.1, 0.2], [0.3, 0.0]],
                                  "b": [[0, 0], [0, 0]]})
    assert np.allclose(gait(0.0), ALPHA0, atol=1e-15)


def test_evaluate_plays_a_result_file_on_its_own_problem(capsys):
    path = PUBLISHED / "optimise" / "fourier-high-energy-h3.json"
    recorded = json.loads(path.read_text())
    assert main(["evaluate", str(path)]) == 0
    out = capsys.readouterr().out
    assert "high Re, energy" in out and f"return {recorded['return']:.4f}" in out


def test_learn_says_how_its_updates_round_the_budget(tmp_path, capsys):
    assert main(["learn", "--method", "ppo", "--steps", "3000", "--eval-every", "3000",
                 "--no-progress", "-o", str(tmp_path / "run")]) == 0
    err = capsys.readouterr().err
    assert "ppo learns in whole updates of 2,048 steps, so it trains 4,096 steps" in err
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["steps"] == 4096


def test_bare_command_version_and_the_american_spelling(capsys):
    assert main([]) == 0
    assert "COMMAND" in capsys.readouterr().out
    with pytest.raises(SystemExit) as stop:
        build_parser().parse_args(["--version"])
    assert stop.value.code == 0 and capsys.readouterr().out.startswith("swimbench ")
    assert build_parser().parse_args(["optimize", "--harmonics", "2"]).harmonics == [2]


def test_one_output_flag_and_the_old_spelling():
    parser = build_parser()
    for command in (["optimise"], ["learn", "--method", "ppo"], ["bench", "c.toml"]):
        for flag in ("-o", "--output", "--out"):
            assert parser.parse_args([*command, flag, "somewhere"]).out == "somewhere"
    args = parser.parse_args(["mpc", "--max-episode-steps", "7"])
    assert args.steps == 7 and parser.parse_args(["mpc", "--steps", "7"]).steps == 7


def test_every_help_has_examples_of_its_own_command(capsys):
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices
    for name, command in commands.items():
        text = command.format_help()
        assert "examples:" in text, name
        lines = text.split("examples:", 1)[1].split("\n")
        shown = [line.strip() for line in lines if line.strip()]
        canonical = "optimise" if name == "optimize" else name
        assert shown and all(line.startswith(f"swimbench {canonical}") for line in shown), name
    assert set(EXAMPLES) == {n for n in commands if n != "optimize"}


def _tree(folder: Path) -> dict:
    return {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_a_dry_run_writes_nothing_into_its_results_folder(tmp_path, capsys):
    """bench --dry-run plans, times the learners nothing has timed (in a temporary folder) and
    estimates; --out is neither created nor touched (no bench.json, no lock, no calibration)."""
    config = tmp_path / "tiny.toml"
    config.write_text('name = "tiny"\nswimmers = ["low"]\ntasks = ["distance"]\nseeds = 1\n'
                      'methods = ["bfg", "ars"]\n[optimise]\nharmonics = 1\nsweep = []\n'
                      'starts = 1\nceiling = false\nceiling_from_policies = false\n'
                      '[learn]\nsteps = 4000\neval_every = 2000\naction_ranges = [0.15]\n')
    fresh = tmp_path / "fresh"
    assert main(["bench", str(config), "-o", str(fresh), "--dry-run", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "estimated time" in out and "speed ars" in out and not fresh.exists()
    assert main(["bench", str(config), "-o", str(fresh), "--workers", "1"]) == 0
    before = _tree(fresh)
    more = tmp_path / "more.toml"
    more.write_text(config.read_text().replace('["bfg", "ars"]', '["bfg", "ars", "trpo"]'))
    assert main(["bench", str(more), "-o", str(fresh), "--dry-run", "--workers", "1"]) == 0
    assert "speed trpo" in capsys.readouterr().out
    assert _tree(fresh) == before


def test_learn_takes_a_config_file_and_hyperparams_and_records_where_each_came_from(tmp_path):
    """A --config file's values, a --hyperparams flag on top of the file's, both recorded in
    config.json (sources) and applied to the model (metrics.json's hyperparameters); TensorBoard
    events of every evaluation; a second trial with the same overrides trains alone."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    config = tmp_path / "learn.toml"
    config.write_text('method = "ppo"\nsteps = 4096\neval_every = 2048\nseed = [0, 1]\n'
                      '[hyperparams]\nlearning_rate = 1e-4\nn_epochs = 4\n')
    out, logs = tmp_path / "runs", tmp_path / "tb"
    assert main(["learn", "--config", str(config), "--hyperparams", "n_epochs:2", "-o", str(out),
                 "-tb", str(logs), "--no-progress"]) == 0
    for seed in (0, 1):
        run = out / f"ppo-low-distance-s{seed}"
        recorded = json.loads((run / "config.json").read_text())
        assert recorded["hyperparams"] == {"learning_rate": 1e-4, "n_epochs": 2}
        assert recorded["sources"]["steps"] == "config" and recorded["sources"]["task"] == \
            "default" and recorded["sources"]["hyperparams.n_epochs"] == "flag"
        metrics = json.loads((run / "metrics.json").read_text())
        assert metrics["hyperparameters"]["learning_rate"] == 1e-4
        assert metrics["hyperparameters"]["n_epochs"] == 2
        assert metrics["population_size"] == 1  # trained alone
        events = EventAccumulator(str(logs / run.name))
        events.Reload()
        rewards = [e.value for e in events.Scalars("eval/mean_reward")]
        curve = [float(line.split(",")[2]) for line in
                 (run / "curve.csv").read_text().splitlines()[1:]]
        assert rewards == pytest.approx(curve, rel=1e-6)


def test_plot_curves_draws_runs_with_seeds_as_a_band(tmp_path):
    from swimbench.curves import band, read_runs

    runs = sorted((PUBLISHED / "runs" / "low-distance" / "ppo").glob("seed*"))
    groups = read_runs(runs)
    (name,) = groups
    assert name == "PPO, low Re distance" and len(groups[name]) == len(runs)
    steps, mean, low, high = band(groups[name])
    assert np.all(low <= mean) and np.all(mean <= high) and steps[0] == 0
    assert main(["plot", "curves", *map(str, runs), "-o", str(tmp_path / "c.png")]) == 0
    assert (tmp_path / "c.png").stat().st_size > 10_000


@pytest.mark.parametrize("method,steps,more", [("ppo", 2048, 4096), ("ars", 2000, 4000)])
def test_a_finished_run_is_extended_as_if_trained_longer(method, steps, more, tmp_path):
    """learn keeps the final checkpoint; --resume with a larger --steps extends the run, and the
    result equals a run trained with the larger budget from the start; a run without a kept
    checkpoint (the bench's) is refused with one line."""
    from swimbench.rl.train import LearnConfig, train

    common = ["learn", "--method", method, "--eval-every", str(steps), "--no-progress"]
    assert main([*common, "--steps", str(steps), "-o", str(tmp_path / "run")]) == 0
    assert (tmp_path / "run" / "checkpoint" / "latest.json").is_file()
    # --resume takes what the flags leave out from the run's own record
    assert main(["learn", "--resume", "--steps", str(more), "--no-progress", "-o",
                 str(tmp_path / "run")]) == 0
    assert main([*common, "--steps", str(more), "-o", str(tmp_path / "long")]) == 0
    read = lambda p: [r.split(",")[0::2] for r in (p / "curve.csv").read_text().splitlines()]
    assert read(tmp_path / "run") == read(tmp_path / "long")
    assert (tmp_path / "run" / f"metrics-{steps}.json").is_file()
    extended = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert extended["steps"] == more and extended["final_return"] == json.loads(
        (tmp_path / "long" / "metrics.json").read_text())["final_return"]
    bench_like = tmp_path / "bench-like"
    train(LearnConfig(method, "low", "distance", steps=steps, eval_every=steps), bench_like,
          progress=False)
    with pytest.raises(ValueError, match="kept no final checkpoint"):
        train(LearnConfig(method, "low", "distance", steps=more, eval_every=steps), bench_like,
              resume=True, progress=False)


def test_optimise_says_what_its_solves_are():
    """'--starts 2' and '109 solves' are not a contradiction: the table's note says what the
    search solved from its starts."""
    from swimbench.optim.cli import solves_line

    result = json.loads((PUBLISHED / "optimise" / "fourier-low-distance-h3.json").read_text())
    line = solves_line(result)
    st = result["starts"]
    assert f"{st['count']} solves = {st['generated']} start(s)" in line
    parts = line.split(" solves = ", 1)[1].split(";")[0]
    counts = [int(n) for n in re.findall(r"(\d+) [a-z]", parts)]
    assert sum(counts) == st["count"] and f"{st['solved']} converged" in line


def test_a_compile_says_so_first_and_only_once(tmp_path, monkeypatch):
    from swimbench import kernels

    monkeypatch.setenv("SWIMBENCH_CACHE", str(tmp_path))
    said = []
    code = "double twice(double x) { return 2 * x; }\n"
    assert kernels.compile_shared_library(code, on_compile=lambda: said.append(1)) is not None
    assert kernels.compile_shared_library(code, on_compile=lambda: said.append(2)) is not None
    assert said == [1]


def test_gym_make_vec_gives_the_batched_swimmers_as_a_gymnasium_vector_env():
    import gymnasium as gym

    from swimbench.vector import SwimmerVectorEnv

    env = gym.make_vec("swimbench/Swimmer-v0", num_envs=3, vectorization_mode="vector_entry_point",
                       task="energy")
    assert isinstance(env, SwimmerVectorEnv) and env.observation_space.shape == (3, 4)
    obs, _ = env.reset(seed=0)
    policy, total = GaitPolicy(bfg()), np.zeros(3)
    for k in range(1000):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += reward
        assert not terminated.any() and truncated.all() == (k == 999)
    assert info["_final_obs"].all() and info["final_obs"][0][3] == pytest.approx(40.0)
    assert np.allclose(obs, obs[0]) and obs[0][3] == 0.0  # the next episode's start
    assert total == pytest.approx([run_episode(policy, "low", "energy")["return"]] * 3, rel=1e-12)


@pytest.mark.parametrize("make,steps", [
    (dict(), 1000),  # the spec's: the protocol's episode
    (dict(max_episode_steps=1500), 1500),  # longer than the protocol's, as Gymnasium promises
    (dict(max_episode_steps=7), 7)])
def test_gym_make_takes_the_episode_length_from_the_spec(make, steps):
    import gymnasium as gym

    assert gym.spec("swimbench/Swimmer-v0").max_episode_steps == 1000
    env = gym.make("swimbench/Swimmer-v0", disable_env_checker=True, **make)
    obs, _ = env.reset(seed=0)
    taken, truncated = 0, False
    while not truncated:
        obs, _, terminated, truncated, _ = env.step(np.zeros(2))
        taken += 1
        assert not terminated and taken <= steps
    assert taken == steps and obs[3] == pytest.approx(steps * 0.04)
    assert env.spec.max_episode_steps == steps


@pytest.mark.parametrize("make,culprit", [
    (lambda gym: gym.make("swimbench/Swimmer-v0", max_steps=2000), "max_steps=2000"),
    (lambda gym: gym.make_vec("swimbench/Swimmer-v0", num_envs=2, max_steps=1500,
                              vectorization_mode="vector_entry_point"), "max_steps=1500"),
    (lambda gym: gym.make_vec("swimbench/Swimmer-v0", num_envs=2, max_episode_steps=-1,
                              vectorization_mode="vector_entry_point"), "max_episode_steps=-1")])
def test_an_episode_length_gymnasium_would_not_honour_is_refused(make, culprit):
    """max_steps through gym.make would end episodes before a longer max_episode_steps: refused,
    naming it; the batched swimmers cannot run without a limit."""
    import gymnasium as gym

    with pytest.raises(ValueError, match=re.escape(culprit)):
        make(gym)


def test_gym_make_vec_takes_the_episode_length_from_its_keyword():
    import gymnasium as gym

    env = gym.make_vec("swimbench/Swimmer-v0", num_envs=2, vectorization_mode="vector_entry_point",
                       max_episode_steps=5)
    env.reset(seed=0)
    truncated = [env.step(np.zeros((2, 2)))[3].all() for _ in range(5)]
    assert truncated == [False] * 4 + [True]


def test_the_swimmer_of_a_protocol_flag_is_the_one_played(capsys):
    """--protocol link_length=... drag_ratio=... builds the low-Re swimmer they name (and no
    other: they leave the high-Re swimmer as it is), and the result says so."""
    from swimbench.model import make_swimmer

    assert main(["evaluate", "bfg", "--protocol", "link_length=0.4", "drag_ratio=3"]) == 0
    out = capsys.readouterr().out
    expected = run_episode(GaitPolicy(bfg()), make_swimmer("low", link_length=0.4,
                                                           drag_ratio=3.0))["return"]
    assert f"return {expected:.4f}" in out and "low-Re links 0.4 m long" in out
    assert expected != pytest.approx(run_episode(GaitPolicy(bfg()), "low")["return"])
    from swimbench.variants import Variant

    v = Variant.make({"link_length": 0.4, "drag_ratio": 3})
    assert v.swimmer("high") == make_swimmer("high") and not v.acts_on("high", "distance")
    assert "link_length" not in Variant().to_dict()  # earlier variants' files read as before


def test_the_connection_map_names_theta_as_a_letter():
    """The connection map's titles are mathtext: -A_theta as the Greek letter, not the word."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from swimbench.maps import plot_connection
    from swimbench.model import make_swimmer

    fig, axes = plt.subplots(1, 3)
    plot_connection(axes, make_swimmer("low"), resolution=5)
    assert [ax.get_title() for ax in axes] == ["low Re: $-A_{x}$", "low Re: $-A_{y}$",
                                               "low Re: $-A_{\\theta}$"]
    plt.close(fig)

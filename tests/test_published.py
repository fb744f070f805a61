"""The published paper grid (``published/paper``) is what ``configs/paper.toml`` asks for, and it
is self-consistent: every finished trial ran the full budget, the committed table and verdicts are
the ones ``swimbench report`` computes from the folder, policies replay to the returns they
recorded, and no policy beats the ceiling of its problem. Nothing here is recomputed beyond a few
episodes. The folder may carry extensions of the grid (``configs/fairfight-tuned.toml`` or
``configs/fairfight.toml``: more methods; ``configs/robustness.toml``: the robustness track): every
job of the paper grid is finished, and an extension's finished trials are held to the same checks
while it runs (committed as trials finish, the report rebuilt with every commit of results).
"""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest

from swimbench.bench.config import MAX_CELL_SEEDS, load_config
from swimbench.bench.layout import SEEDS_FILE, with_added_seeds
from swimbench.bench.plan import plan
from swimbench.evaluation import ActionReplay, run_episode
from swimbench.reports import markdown as pages
from swimbench.reports.report import (all_verdicts, robustness_verdicts, table_paths,
                                      verdicts_path)
from swimbench.reports.results import load_results
from swimbench.reports.table import build_table, write_table
from swimbench.rl.runs import load_run_policy

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED = ROOT / "published" / "paper"
CONFIG = ROOT / "configs" / "paper.toml"
ROBUSTNESS = ROOT / "configs" / "robustness.toml"
FAIRFIGHT = ROOT / "configs" / "fairfight.toml"  #: the methods an extension may add
PHASE_PERIOD = ROOT / "configs" / "phase-period.toml"  #: ... and phase-DDPG without BFG's period
PAGE = ROOT / "docs" / "results" / "paper.md"
CONVERGENCE = ROOT / "benchmarks" / "results" / "optim_convergence.json"
README = ROOT / "README.md"
HEADLINE_IMAGE = ROOT / "docs" / "images" / "headline.png"
ANIMATION_PAGE = ROOT / "docs" / "command-line.md"
ANIMATION = ROOT / "docs" / "images" / "swim-low-distance.gif"
#: cells replayed per run of the test, drawn afresh each time (the draw is in the failure message)
REPLAYED = 3


@pytest.fixture(scope="module")
def results():
    res = load_results(PUBLISHED)
    res.convergence = CONVERGENCE  # as make pages gives it to the results page
    return res


@pytest.fixture(scope="module")
def judged(results):
    """The folder's table, its verdicts and its robustness verdicts, computed once."""
    cells = build_table(results)
    return cells, all_verdicts(results, cells), robustness_verdicts(results)


def _finished_trials(res):
    return [(key, t) for key, trials in res.trials.items() for t in trials if t.finished]


def test_the_folder_is_the_paper_config_at_full_budget(results):
    config = load_config(CONFIG)
    recorded = results.config.to_dict()
    track = recorded.pop("robustness", None)
    expected = config.to_dict()
    methods, paper_methods = recorded.pop("methods"), expected.pop("methods")
    budgets = recorded["learn"].pop("budgets", {})
    assert recorded == expected, \
        "published/paper was run with another config than configs/paper.toml"
    # a method of an extension may train at a budget of its own: the fair fight's
    assert not set(budgets) & set(paper_methods)
    assert budgets == {m: s for m, s in load_config(FAIRFIGHT).learn.budgets if m in methods}
    # the paper's methods, in order, then those of the fair fight it was extended by
    assert methods[:len(paper_methods)] == paper_methods
    extensions = set(load_config(FAIRFIGHT).methods) | set(load_config(PHASE_PERIOD).methods)
    assert set(methods[len(paper_methods):]) <= extensions, methods
    if track is not None:  # the robustness track it may carry is configs/robustness.toml's
        assert track == load_config(ROBUSTNESS).to_dict()["robustness"]
    short = [str(t.path) for (_, _, method), t in _finished_trials(results)
             if t.metrics["steps"] < results.config.learn.steps_for(method)]
    assert not short, f"trials below their full budget: {short[:3]}"


def test_every_job_of_the_paper_config_is_finished(results):
    # with the seeds the [seeding] rule added to the folder (its seeds.json), as a bench plans
    config = with_added_seeds(load_config(CONFIG), PUBLISHED)
    unfinished = [job.key for job in plan(config) if not job.done(PUBLISHED)]
    assert not unfinished, f"{len(unfinished)} jobs unfinished, e.g. {unfinished[:3]}"
    paper = [(key, t) for key, t in _finished_trials(results)
             if key[2].split(":")[0] in config.methods]
    assert len(paper) == sum(1 for job in plan(config) if job.kind == "learn")


def test_added_seeds_are_the_rules_and_published_like_the_others(results):
    """The cells of the folder's seeds file (if the [seeding] rule has run on it) are within its
    cap, each round added seeds to cells that an undecided check read, and their trials live
    in the same run folders as the grid's."""
    path = PUBLISHED / SEEDS_FILE
    if not path.exists():
        assert not results.more_seeds()
        return
    record = json.loads(path.read_text())
    assert all(len(results.config.seeds) < n <= MAX_CELL_SEEDS
               for n in record["cells"].values())
    for step in record["rounds"]:
        read = {cell for check in step["undecided"] for cell in check["cells"]}
        assert set(step["added"]) <= read, step
    assert {f"{s}-{t} {m}": n for (s, t, m), n in results.more_seeds().items()} == \
        record["cells"]


def test_the_committed_table_and_verdicts_are_the_ones_the_report_computes(results, judged,
                                                                           tmp_path):
    report = PUBLISHED / "report.pdf"
    committed_json, committed_csv = table_paths(report)
    assert report.is_file()
    cells, verdicts, robustness = judged
    json_path, csv_path = tmp_path / "table.json", tmp_path / "table.csv"
    write_table(cells, json_path, csv_path)
    assert csv_path.read_text() == committed_csv.read_text()
    assert json_path.read_text() == committed_json.read_text()
    committed = verdicts_path(report).read_text()
    title = committed.splitlines()[0].removeprefix("# ")
    pages.write_verdicts(verdicts, tmp_path / "verdicts.md", title, robustness=robustness)
    assert (tmp_path / "verdicts.md").read_text() == committed


def test_the_results_page_and_the_readme_headline_are_generated_from_the_folder(results, judged,
                                                                               tmp_path):
    """docs/results/paper.md and the README's headline block (with its figure, byte for byte)
    are what ``make pages`` writes from the committed folder: no figure in them is copied."""
    cells, verdicts, robustness = judged
    assert pages.results_page(results, cells, verdicts, robustness) == PAGE.read_text(), \
        "docs/results/paper.md is stale: run make pages"
    readme, image = tmp_path / "README.md", tmp_path / HEADLINE_IMAGE.relative_to(ROOT)
    readme.write_text(README.read_text())
    pages.write_headline(results, cells, verdicts, readme, image)
    assert readme.read_text() == README.read_text(), \
        "the README's headline block is stale: run make pages"
    assert image.read_bytes() == HEADLINE_IMAGE.read_bytes(), \
        "docs/images/headline.png is stale: run make pages"


def test_the_animation_and_its_command_are_generated_from_the_folder(tmp_path, monkeypatch):
    """The docs' animation block is the ``swimbench animate`` command ``make pages`` writes from
    the folder (its best BGPS trial), and that command writes the committed GIF byte for byte."""
    from swimbench.cli import main

    monkeypatch.chdir(ROOT)  # the command names the folder as make pages does, from the root
    res = load_results(PUBLISHED.relative_to(ROOT))
    page = ANIMATION_PAGE.read_text()
    block, argv = pages.animation_block(res, ANIMATION_PAGE.relative_to(ROOT),
                                        ANIMATION.relative_to(ROOT))
    assert pages.replace_block(page, "animation", block) == page, \
        "docs/command-line.md's animation is stale: run make pages"
    argv[argv.index("-o") + 1] = str(tmp_path / "swim.gif")
    assert main(argv) == 0
    assert (tmp_path / "swim.gif").read_bytes() == ANIMATION.read_bytes(), \
        f"{ANIMATION.relative_to(ROOT)} is stale: run make pages"


def test_random_cells_replay_to_their_recorded_returns(results):
    trials = _finished_trials(results)
    draw = random.Random().sample(range(len(trials)), REPLAYED)
    for i in draw:
        (swimmer, task, method_id), trial = trials[i]
        where = f"{trial.path.relative_to(ROOT)} (trial {i} of {len(trials)})"
        policy, policy_swimmer, policy_task = load_run_policy(trial.path)
        assert (policy_swimmer, policy_task) == (swimmer, task), where
        recorded = trial.metrics["final_return"]
        # a phase-DDPG run recorded its final episode through the population's batched float32
        # actor, and replays through that agent's own: on some CPUs (this AMD EPYC) the two round
        # differently, and the 20 published phase-DDPG trials replay within 1e-8 to 1.8e-6 of
        # their records (the 220 PPO/BGPS trials exactly); their actions.json replays exactly
        rel = 1e-5 if method_id == "phase-ddpg" else 1e-9
        assert run_episode(policy, swimmer, task)["return"] == pytest.approx(
            recorded, rel=rel, abs=1e-9), where
        replay = ActionReplay(trial.actions()["actions"])
        assert run_episode(replay, swimmer, task)["return"] == pytest.approx(
            recorded, rel=1e-9, abs=1e-9), where


def test_the_ceilings_replay_and_no_policy_beats_them(results):
    for (swimmer, task), record in results.ceiling.items():
        assert run_episode(ActionReplay(record["actions"]), swimmer, task)["return"] == \
            pytest.approx(record["return"], rel=1e-9, abs=1e-9)
        fourier = [r["return"] for (s, t, _), r in results.fourier.items() if (s, t) == (swimmer,
                                                                                     task)]
        assert max(fourier) <= record["return"] + 1e-9, (swimmer, task)
    above = [(str(t.path.relative_to(ROOT)), t.metrics["final_return"])
             for (swimmer, task, _), t in _finished_trials(results)
             if t.metrics["final_return"] > results.ceiling_return(swimmer, task)]
    assert not above, f"policies above their ceiling (re-solve it from them): {above}"


#: the paper grid's trials that this machine does not reproduce: their step-0 evaluation (the
#: untrained policy, from the seed alone) differs from today's in the sixth or seventh digit.
#: The code of the commits they were trained at gives today's value here too, and bench.json
#: records another CPU model for them (docs/reproducibility.md): the CPU, not the code, is the
#: likely cause. Issue 28, item 8 retrains them; then this list empties.
KNOWN_DRIFT = ("ppo", "bgps", "bgps-optimal", "phase-ddpg")


def test_step_zero_evaluations_are_todays_code(results):
    """Every published learner's seed-0 trial (low-Re distance) starts where today's code
    starts it: its untrained policy, rebuilt from its config, plays its curve's step-0 return to
    the bit. A family trained by an earlier state of the code shows here, not by accident; the
    known ones (:data:`KNOWN_DRIFT`) must still differ, so the list stays true."""
    import torch

    from swimbench import methods
    from swimbench.io import read_columns, read_json, source_fingerprint
    from swimbench.rl.train import Session

    torch.set_num_threads(1)  # as every trial trained (another count sums in another order)
    seen, trained_by = {}, {}
    for (swimmer, task, method_id), trials in sorted(results.trials.items()):
        if (swimmer, task) != ("low", "distance") or methods.get(method_id).id in seen:
            continue  # one problem, one column of each method (its first action range)
        for dr in (False, True):
            run = next((t.path for t in trials if t.seed == 0 and t.finished), None)
            if dr:
                run = run.parents[1] / f"{run.parent.name}-dr" / run.name if run else None
            if run is None or not (run / "metrics.json").is_file():
                continue
            config = read_json(run / "config.json")
            session = Session(config, run, progress=False)
            today = session._episode(session._new_agent())["return"]
            recorded = read_columns(run / "curve.csv")["return"][0]
            family = methods.get(method_id).id + ("-dr" if dr else "")
            seen[family] = today == recorded
            # the code a trial was trained by is recorded with its metrics
            trained_by[family] = (read_json(run / "metrics.json").get("versions")
                                  or {}).get("source")
    drifted = {f for f, same in seen.items() if not same}
    assert drifted == set(KNOWN_DRIFT), (
        f"trials whose step-0 evaluation differs from today's code: "
        f"{ {f: trained_by[f] or 'source not recorded' for f in sorted(drifted)} }; known: "
        f"{sorted(KNOWN_DRIFT)}")
    # a trial that records today's source fingerprint must start where today's code starts it
    assert not {f for f in drifted if trained_by[f] == source_fingerprint()}
    assert {"ppo-dr", "ppo-tuned", "bgps-tuned"} <= set(seen)  # trained by today's code

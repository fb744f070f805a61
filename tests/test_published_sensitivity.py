"""The published sensitivity study (``published/sensitivity``) is what ``configs/sensitivity.toml``
asks for, and it is self-consistent, in every protocol: every finished trial ran the full budget,
the committed table and sensitivity pages are the ones ``swimbench report`` computes from the
folder, policies replay under their protocol to the returns they recorded, and no policy beats its
protocol's ceiling. The study runs over several sittings and is committed as its jobs finish, so
these checks hold for what has finished; nothing here is recomputed beyond a few episodes.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from swimbench.bench.config import load_config
from swimbench.evaluation import ActionReplay, run_episode
from swimbench.io import read_json, write_json
from swimbench.reports import markdown as pages
from swimbench.reports.report import (all_verdicts, reference_verdicts, robustness_verdicts,
                                      sensitivity_path, table_paths)
from swimbench.reports.results import load_results, load_variants
from swimbench.reports.sensitivity import summary
from swimbench.reports.table import build_table, write_table
from swimbench.rl.runs import CONFIG as RUN_CONFIG, load_run_policy, run_variant
from swimbench.variants import Variant

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED = ROOT / "published" / "sensitivity"
PAGE = ROOT / "docs" / "results" / "sensitivity.md"
CONFIG = ROOT / "configs" / "sensitivity.toml"
#: trials replayed per run of the test, drawn afresh each time (the draw is in the failure message)
REPLAYED = 3


@pytest.fixture(scope="module")
def results():
    return load_results(PUBLISHED)


@pytest.fixture(scope="module")
def protocols(results):
    """[(name, Variant, Results)]: the default protocol's key cells, then every variant's."""
    default, variants = load_variants(results)
    return [("default", Variant(), default)] + [
        (name, results.config.variants[name], res) for name, res in variants.items()]


def _finished(res):
    return [(key, t) for key, trials in res.trials.items() for t in trials if t.finished]


def test_the_folder_is_the_sensitivity_config_at_full_budget(results, protocols):
    config = load_config(CONFIG)
    assert results.config.to_dict() == config.to_dict(), \
        "published/sensitivity was run with another config than configs/sensitivity.toml"
    short = [str(t.path) for _, _, res in protocols for _, t in _finished(res)
             if t.metrics["steps"] < config.learn.steps]
    assert not short, f"trials below the full budget of {config.learn.steps} steps: {short[:3]}"
    assert any(_finished(res) for _, _, res in protocols), "no finished trial is published"


def test_the_committed_table_and_sensitivity_pages_are_the_ones_the_report_computes(results,
                                                                                   tmp_path):
    report = PUBLISHED / "report.pdf"
    committed_json, committed_csv = table_paths(report)
    assert report.is_file()
    json_path, csv_path = tmp_path / "table.json", tmp_path / "table.csv"
    cells = build_table(results)
    write_table(cells, json_path, csv_path)
    assert csv_path.read_text() == committed_csv.read_text()
    assert json_path.read_text() == committed_json.read_text()
    # flips are measured against the paper grid's verdicts, as make pages and the report do
    study = summary(results, reference=reference_verdicts(ROOT / "published" / "paper"))
    write_json(tmp_path / "sensitivity.json", study)
    assert (tmp_path / "sensitivity.json").read_text() == sensitivity_path(report).read_text()
    # the docs site's page of the study is generated from the same folder (make pages)
    page = pages.results_page(results, cells, all_verdicts(results, cells),
                              robustness_verdicts(results), study)
    assert page == PAGE.read_text(), "docs/results/sensitivity.md is stale: run make pages"


def test_random_trials_replay_under_their_protocol_to_their_recorded_returns(protocols):
    trials = [(name, variant, key, t) for name, variant, res in protocols
              for key, t in _finished(res)]
    for i in random.Random().sample(range(len(trials)), min(REPLAYED, len(trials))):
        name, variant, (swimmer, task, method_id), trial = trials[i]
        where = f"{trial.path.relative_to(ROOT)} ({name}, trial {i} of {len(trials)})"
        recorded_variant = run_variant(read_json(trial.path / RUN_CONFIG))
        changed = variant.acts_on(swimmer, task, method_id)
        assert recorded_variant == (variant.for_learner(method_id) if changed else Variant()), where
        env = recorded_variant.env_kwargs(swimmer)
        policy, policy_swimmer, policy_task = load_run_policy(trial.path)
        assert (policy_swimmer, policy_task) == (swimmer, task), where
        recorded = trial.metrics["final_return"]
        assert run_episode(policy, task=task, **env)["return"] == pytest.approx(
            recorded, rel=1e-9, abs=1e-9), where
        replay = ActionReplay(trial.actions()["actions"])
        assert run_episode(replay, task=task, **env)["return"] == pytest.approx(
            recorded, rel=1e-9, abs=1e-9), where


def test_every_protocols_ceiling_replays_and_no_policy_beats_it(protocols):
    for name, variant, res in protocols:
        for (swimmer, task), record in res.ceiling.items():
            if record is None:
                continue
            env = Variant.of_record(record).env_kwargs(swimmer)
            replayed = run_episode(ActionReplay(record["actions"]), task=task, **env)["return"]
            assert replayed == pytest.approx(record["return"], rel=1e-9, abs=1e-9), (name, swimmer)
            fourier = [r["return"] for (s, t, _), r in res.fourier.items()
                       if (s, t) == (swimmer, task) and r is not None]
            assert max(fourier, default=-float("inf")) <= record["return"] + 1e-9, (name, swimmer)
        above = [(str(t.path.relative_to(ROOT)), t.metrics["final_return"])
                 for (swimmer, task, _), t in _finished(res)
                 if res.ceiling.get((swimmer, task)) is not None
                 and t.metrics["final_return"] > res.ceiling_return(swimmer, task)]
        assert not above, f"{name}: policies above their ceiling (re-solve it from them): {above}"

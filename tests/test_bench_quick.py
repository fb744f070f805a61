"""The quick grid for real, trimmed to the test budget: one swimmer and task, every method (the
paper's and the fair fight's library learners), two action ranges, two seeds, one PPO update per
trial (SAC and TD3: 2048 steps of their random warm-up), the robustness track (every kind of its
jobs: domain-randomised trials, held-out episodes of every controller and of the learners trained
either way) and the key cells again under one protocol variant (the sensitivity study's path).
The run is interrupted with Ctrl-C once a few trials have finished, then resumed; the report is
built from the result.

Trimmed from configs/quick.toml (same methods and pipeline, fewer cells) so that the whole file
stays within about two minutes on the 2-core machine; ``swimbench bench configs/quick.toml`` is
the full demo.
"""

import functools
import json
import os
import shutil
import signal
import subprocess
import threading
import time
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
from benchutil import base_section, bench_command, run_bench, write_config
from pypdf import PdfReader

from swimbench.bench import layout
from swimbench.bench.config import load_config
from swimbench.bench.jobs import execute
from swimbench.bench.plan import plan
from swimbench.evaluation import run_episode
from swimbench.gaits import GaitPolicy, load_gait
from swimbench.reports.pagecheck import LayoutWarning
from swimbench.reports.report import (all_verdicts, robustness_verdicts, settings_blocks,
                                      write_report)
from swimbench.reports.results import load_results
from swimbench.reports.table import build_table
from swimbench.reports.verdicts import reading

#: populations of two: a population's trials finish together, and larger ones would finish the
#: grid in a few bursts, too few to interrupt between
LEARN = dict(steps=2048, eval_every=2048, checkpoint_every=1024, action_ranges=[0.3, 0.1],
             population_size=2)
OPTIMISE = dict(sweep=[1, 2, 3], starts=1)
#: quick.toml's robustness track with two perturbations (one drawn at reset, one mid-episode)
ROBUSTNESS = {**base_section("robustness"), "perturbations": ["mismatch", "shove"]}
#: key cells under a joint limit of 0.8 rad; without the optimiser's (Optimal-3 and the ceiling:
#: tens of seconds even at one start), whose bench jobs under a variant test_variants.py runs
SENSITIVITY = dict(methods=["bfg", "ppo", "bgps"], action_ranges=[0.1], ceiling=False,
                   variants={"joint-0.8": {"alpha_max": 0.8}})
VARIANT_TRIALS = 2 * 2  # seeds x (PPO, BGPS at 0.1)


def _metrics_files(out, dr: bool | None = None):
    """Finished trials' metrics; ``dr`` True/False: only those trained with/without domain
    randomisation."""
    return sorted(p for p in out.glob("runs/*/*/seed*/metrics.json")
                  if dr is None or p.parent.parent.name.endswith(layout.DR_SUFFIX) == dr)


def _variant_files(out):
    return sorted(out.glob("variants/*/runs/*/*/seed*/metrics.json"))


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """Run the trimmed grid: Ctrl-C after three learning runs finish, then run it again."""
    base = tmp_path_factory.mktemp("quick")
    config = write_config(base / "quick-test.toml", name="quick-test", swimmers=["low"],
                          tasks=["distance"], seeds=2, learn=LEARN, optimise=OPTIMISE,
                          robustness=ROBUSTNESS, sensitivity=SENSITIVITY)
    out = base / "results"
    # the bench must take Ctrl-C as a terminal delivers it, whatever this process inherited
    proc = subprocess.Popen(bench_command(config, out, "--workers", "2"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # read its output as it comes: the interrupt must fall after the estimate (the calibration
    # runs trials this short for real, so they finish before it) and after two more trials
    lines, errors = [], []
    readers = [threading.Thread(target=lambda f=f, into=into: into.extend(iter(f.readline, "")))
               for f, into in ((proc.stdout, lines), (proc.stderr, errors))]
    for reader in readers:
        reader.start()
    deadline = time.monotonic() + 300
    started = None
    while proc.poll() is None and time.monotonic() < deadline:
        if started is None and any("estimated time" in line for line in lines):
            started = len(_metrics_files(out))
        if started is not None and len(_metrics_files(out)) >= max(3, started + 2):
            break
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C sends: the whole process group
    proc.wait(timeout=60)
    for reader in readers:
        reader.join()
    stdout, stderr = "".join(lines), "".join(errors)
    before = {p: p.stat().st_mtime_ns for p in _metrics_files(out)}
    before_variant = {p: p.stat().st_mtime_ns for p in _variant_files(out)}
    interrupted = build_table(load_results(out))
    second = run_bench(config, out, "--workers", "2")
    return SimpleNamespace(out=out, config=config, first=(proc.returncode, stdout, stderr),
                           before=before, before_variant=before_variant,
                           interrupted=interrupted, second=second)


def test_interrupted_bench_resumes_without_redoing_finished_trials(quick):
    code, stdout, stderr = quick.first
    assert code == 130, (stderr, stdout[-2000:])
    assert "interrupted" in stderr and "run the same command again" in stderr
    assert "estimated time" in stdout
    # seeds x (PPO, phase-DDPG, PPO-tuned, SAC, TD3, TRPO, ARS; BGPS, BGPS-opt, BGPS-tuned at two
    # ranges; PPO, BGPS and BGPS-opt with domain randomisation)
    total = 2 * (7 + 3 * 2) + 2 * 3
    assert 3 <= len(quick.before) < total, "the interrupt came too late to test resuming"
    # nothing half-done was counted: the table after the interrupt has exactly the finished runs
    learned = [c for c in quick.interrupted if c.planned > 1]
    assert sum(len(c.values) for c in learned) == len([p for p in quick.before
                                                       if p in _metrics_files(quick.out, False)])
    assert quick.second.returncode == 0, quick.second.stderr
    done = len(quick.before) + len(quick.before_variant)
    assert f"learn {total + VARIANT_TRIALS} ({done} done)" in quick.second.stdout
    assert "robustness 48 (" in quick.second.stdout  # (4 + 3 x 2 x 2) methods x 3 settings
    after = {p: p.stat().st_mtime_ns for p in _metrics_files(quick.out)}
    assert len(after) == total
    assert all(after[p] == mtime for p, mtime in quick.before.items())
    # the variant's trials resumed the same way, each in its own sub-tree, under its protocol
    after = {p: p.stat().st_mtime_ns for p in _variant_files(quick.out)}
    assert len(after) == VARIANT_TRIALS
    assert all(after[p] == mtime for p, mtime in quick.before_variant.items())
    for path in after:
        assert json.loads(path.read_text())["config"]["variant"]["alpha_max"] == 0.8
    bench = json.loads((quick.out / "bench.json").read_text())
    assert [s["interrupted"] for s in bench["sessions"]] == [True, False]
    # the bench trained its trials as populations of two (which trials pair up depends on when
    # the interrupt came; the pairing itself: test_bench_config)
    sizes = [json.loads(p.read_text())["population_size"] for p in _metrics_files(quick.out)]
    assert set(sizes) <= {1, 2} and sizes.count(2) >= 4
    # the domain-randomised trials trained as populations of their own, on the config's
    # disturbances (each agent on its own seed's: tests/test_rl_population.py)
    dr_sizes = []
    for path in _metrics_files(quick.out, True):
        metrics = json.loads(path.read_text())
        dr_sizes.append(metrics["population_size"])
        assert metrics["config"]["perturbation"] == {"start": 0.0, "action_noise": 0.0,
                                                     "mismatch": 0.25, "shove": 0.25}
    assert len(dr_sizes) == 6 and set(dr_sizes) <= {1, 2} and dr_sizes.count(2) >= 2


def test_every_robustness_job_wrote_its_held_out_episodes(quick, tmp_path):
    config = load_config(quick.config)
    track = config.robustness
    jobs = [j for j in plan(config) if j.kind == "robustness"]
    for job in jobs:
        record = json.loads(job.output(quick.out).read_text())
        held_out = record["episode_seeds"]
        assert held_out == list(track.episode_seeds[:len(held_out)])
        assert not set(held_out) & set(config.seeds)  # seeds training never saw
        assert len(record["returns"]) == len(held_out) == (1 if job.params["perturbation"] is None
                                                          else track.episodes)
        if job.params["method"] == "mpc":
            assert [len(e["solve_s"]) for e in record["mpc"]] == [track.steps] * len(held_out)
    # the open-loop optimum, unperturbed, is its own replay over the track's episode length
    gait = load_gait(layout.fourier_path(quick.out, "low", "distance", 3))
    nominal = json.loads(layout.robustness_path(quick.out, "low", "distance", "optimal",
                                                "nominal").read_text())
    assert nominal["returns"] == [run_episode(GaitPolicy(gait), "low", "distance",
                                              max_steps=track.steps)["return"]]
    # a learner's held-out episodes, played again from its saved policy: the same returns
    job = next(j for j in jobs if j.params["method"] == "bgps-optimal:0.3" and j.params["dr"]
               and j.params["setting"] == "shove-0.25")
    copy = tmp_path / "again"
    shutil.copytree(quick.out, copy)
    job.output(copy).unlink()
    execute(job, str(copy))
    again = json.loads(job.output(copy).read_text())
    assert again["returns"] == json.loads(job.output(quick.out).read_text())["returns"]
    assert again["trained_with"]["shove"] == 0.25


def test_rerun_of_a_finished_bench_does_nothing(quick):
    assert quick.second.returncode == 0
    third = run_bench(quick.config, quick.out, "--workers", "2")
    assert third.returncode == 0, third.stderr
    assert "estimated time: 0 min 00 s" in third.stdout
    assert "[1/" not in third.stdout  # no job ran


@pytest.fixture(scope="module")
def report(quick, tmp_path_factory):
    """The report of the run (built once): the paths written, and the warnings about text a
    reader could not read on its pages."""
    folder = tmp_path_factory.mktemp("report")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LayoutWarning)
        written = write_report(quick.out, folder / "report.pdf")
    return folder, written, [str(w.message) for w in caught if w.category is LayoutWarning]


@pytest.fixture(scope="module")
def reader(report):
    """The report's PDF, read once."""
    return PdfReader(report[1][0])


#: the title each part of the report opens its pages with, in page order
TITLES = ("swimbench report: ", "Figure 2: ", "Table 1, ", "Figure 3: ", "Figure 4: ",
          "Optimisation: ", "Aggregate statistics", "Verdicts: ", "Verdicts (continued)",
          "Verdicts (fair fight)", "Robustness: held-out", "Robustness: where closed loop",
          "Sensitivity: the key cells", "Sensitivity: which", "Appendix: ")


@functools.lru_cache(maxsize=None)
def _texts(reader) -> tuple[str, ...]:
    """Every page's text (extracted once: pypdf takes a while over a page)."""
    return tuple(page.extract_text() for page in reader.pages)


def _titles(reader) -> list[str]:
    """Each page's title (of TITLES: the first a line of its text starts with)."""
    found = []
    for text in _texts(reader):
        lines = [line.strip() for line in text.splitlines()]
        found.append(next(t for t in TITLES if any(line.startswith(t) for line in lines)))
    return found


def _page(reader, title: str) -> str:
    """The text of the first page of the part titled ``title``."""
    return _texts(reader)[_titles(reader).index(title)]


def test_report_from_the_run(quick, report, reader):
    tmp_path, written, _ = report
    pdf_path = tmp_path / "report.pdf"
    assert written == [pdf_path, tmp_path / "report-table1.json", tmp_path / "report-table1.csv",
                       tmp_path / "report-verdicts.md", tmp_path / "report-sensitivity.json"]
    # the Markdown verdicts are the report's, one numbered claim each, with their status
    verdicts = all_verdicts(load_results(quick.out), build_table(load_results(quick.out)))
    markdown = written[3].read_text()
    for v in verdicts:
        assert f"**{v.key}. {v.claim}**: *{v.status}*" in markdown
        assert all(line in markdown for line in v.lines)
    # and, after them, the robustness page's verdict on every problem and perturbation
    res = load_results(quick.out)
    head, rows = robustness_verdicts(res)
    assert len(rows) == len(res.config.problems) * len(res.config.robustness.perturbations)
    section = markdown.split("## Robustness: where closed loop overtakes open loop\n", 1)[1]
    assert section.startswith(f"\n{head}\n") and head.startswith("Closed loop overtakes")
    for first, *rest in rows:
        assert f"- {first}\n" in section and all(f"   - {line}" in section for line in rest)
    assert not list(tmp_path.glob(".*part*"))
    # the answer first, then the paper's Table 1 and figures, the optima and the statistics, the
    # verdicts (the fair fight's too), the robustness track's two, the study's two, the appendix
    assert list(dict.fromkeys(_titles(reader))) == list(TITLES)
    assert _texts(reader)[0].startswith("swimbench report: quick-test")
    table_text = _page(reader, "Table 1, ")
    # every cell ran: "not run" appears only in the footnote that explains it
    assert table_text.count("not run") == 1
    # every mean in the table, recomputed from the result files themselves
    expected = {}
    for run in quick.out.glob("runs/low-distance/*"):
        if run.name.endswith(layout.DR_SUFFIX):
            continue  # the robustness track's trials are not the table's
        values = [json.loads(m.read_text())["final_return"] for m in run.glob("seed*/metrics.json")]
        expected[run.name] = np.mean(values)
    for method in ("bfg", "optimal"):
        path = quick.out / "evaluations" / f"{method}-low-distance.json"
        expected[method] = json.loads(path.read_text())["return"]
    expected["ceiling"] = json.loads(
        (quick.out / "optimise" / "ceiling-low-distance.json").read_text())["return"]
    assert len(expected) == 2 + 7 + 3 * 2 + 1
    for name, value in expected.items():
        assert f"{value:.2f}" in table_text, (name, value)
    assert "111.05" in table_text and "130.80" in table_text  # the paper's BFG, BGPS (0.1)
    cells = json.loads((tmp_path / "report-table1.json").read_text())["cells"]
    by_method = {c["method"].replace(":", "-r"): c for c in cells}
    for name, value in expected.items():
        if name != "ceiling":
            assert by_method[name]["mean"] == pytest.approx(value)
    # the quick config's single start is below the converged default: the page says so
    assert "NOT converged" in _page(reader, "Optimisation: ")
    # one status per claim ("NOT REPRODUCED" counts once, as REPRODUCED)
    statuses = ("REPRODUCED", "UNDECIDED", "CANNOT BE JUDGED")
    verdict_text = _page(reader, "Verdicts: ")
    assert all(f"{k}. " in verdict_text for k in ("1", "2a", "2b", "3"))
    assert sum(verdict_text.count(s) for s in statuses) == 4
    further = _page(reader, "Verdicts (continued)")
    assert all(f"{k}. " in further for k in range(4, 10))  # claims 4-9, numbered on
    assert sum(further.count(s) for s in statuses) == 6
    # the fair fight's page: claims 10-12, numbered on, judged on the quick run's tuned learners
    fair = _page(reader, "Verdicts (fair fight)")
    assert all(f"{k}. " in fair for k in range(10, 13))
    assert sum(fair.count(s) for s in statuses) == 3
    # the robustness pages: a toy run, and the page says so; the verdict names the open-loop
    # optimum's unperturbed return (its file's) and judges both perturbations
    robust = _page(reader, "Robustness: held-out")
    overtakes = _page(reader, "Robustness: where closed loop")
    assert "held-out return under each perturbation" in robust and "NOT A RESULT" in robust
    assert "where closed loop overtakes open loop" in overtakes and "NOT A RESULT" in overtakes
    nominal = json.loads(layout.robustness_path(quick.out, "low", "distance", "optimal",
                                                "nominal").read_text())["returns"][0]
    for perturbation in ("mismatch", "shove"):
        assert f"low-distance, {perturbation}: Optimal-3 (open loop) {nominal:.1f} unperturbed" \
            in overtakes


def test_every_page_of_the_report_can_be_read(report):
    """No text runs off a page, overlaps another, is crossed by a line or covered by a legend,
    or is set below 6 pt (swimbench.reports.pagecheck, run on every page as it is written)."""
    assert report[2] == []


def test_the_report_opens_on_its_answer_and_ends_on_every_setting(quick, reader):
    """Page 1 names every claim with its verdict and the key methods; the appendix holds every
    hyperparameter each learner's runs recorded, nothing cut off."""
    first = _texts(reader)[0]
    squeeze = "".join  # pypdf's spacing aside

    def flat(text):
        return squeeze(text.split())

    res = load_results(quick.out)
    verdicts = all_verdicts(res, build_table(res))
    for v in verdicts:
        assert flat(f"{v.key}. {v.claim}{v.status.upper()}") in flat(first), v.claim
    assert "The paper's claims on these runs" in first and "Pages:" in first
    appendix = flat("".join(text for text, title in zip(_texts(reader), _titles(reader))
                            if title == "Appendix: "))
    recorded = {}
    for path in _metrics_files(quick.out, dr=False):
        metrics = json.loads(path.read_text())
        recorded.setdefault(path.parent.parent.name, metrics["hyperparameters"])
    assert "ppo-tuned" in recorded and len(recorded) == 2 * 3 + 7
    for run, settings in recorded.items():
        for key, value in settings.items():
            shown = f"{key}={value:g}" if isinstance(value, float) else f"{key}={value}"
            assert flat(shown) in appendix, (run, shown)
    assert "learning_rate=0.0006" in appendix  # PPO-tuned's, the RL Zoo's
    for heading, _ in settings_blocks(res):
        assert flat(heading) in appendix


def test_report_prints_not_run_for_a_missing_cell(quick, tmp_path):
    """A trial that never finished is "not run"; and a results folder without robustness results
    and without variants (this copy, with [sensitivity] taken out) has neither's pages, nor a
    -sensitivity.json."""
    copy = tmp_path / "results"
    shutil.copytree(quick.out, copy, ignore=shutil.ignore_patterns("variants"))
    bench = json.loads((copy / "bench.json").read_text())
    del bench["config"]["sensitivity"]
    (copy / "bench.json").write_text(json.dumps(bench))
    for metrics in copy.glob("runs/low-distance/ppo/seed*/metrics.json"):
        metrics.unlink()  # as if PPO had never finished
    shutil.rmtree(copy / "robustness")  # and the robustness track had not started
    written = write_report(copy, tmp_path / "r.pdf")
    reader = PdfReader(tmp_path / "r.pdf")
    text = _page(reader, "Table 1, ")
    assert text.count("not run") == 2  # the PPO cell and the footnote
    cells = json.loads((tmp_path / "r-table1.json").read_text())["cells"]
    ppo = next(c for c in cells if c["method"] == "ppo")
    assert ppo["status"] == "not run" and ppo["mean"] is None and ppo["values"] == []
    titles = _titles(reader)
    assert not [t for t in titles if t.startswith(("Robustness", "Sensitivity"))], titles
    assert "Verdicts (fair fight)" in titles and titles[-1] == "Appendix: "
    assert len(written) == 4 and not (tmp_path / "r-sensitivity.json").exists()


def test_sensitivity_pages_from_the_run(quick, report, reader):
    """The variant's key cells come from its own sub-tree (its own BFG episode and trials, under
    its joint limit), and the pages name them and the verdicts' flips."""
    _, written, _ = report
    summary = json.loads(written[-1].read_text())
    assert [p["name"] for p in summary["protocols"]] == ["default", "joint-0.8"]
    default, variant = summary["protocols"]
    assert variant["variant"]["alpha_max"] == 0.8 and variant["changes"] == ["low-distance"]
    root = quick.out / "variants" / "joint-0.8"
    cells = {c["method"]: c for c in variant["cells"]}
    assert set(cells) == {"bfg", "ppo", "bgps:0.1"}
    record = json.loads((root / "evaluations" / "bfg-low-distance.json").read_text())
    assert cells["bfg"]["mean"] == record["return"] and record["variant"]["alpha_max"] == 0.8
    assert not (root / "optimise").exists()  # no optimisation asked of the variant
    runs = [json.loads(p.read_text())["final_return"] for p in
            sorted((root / "runs" / "low-distance" / "ppo").glob("seed*/metrics.json"))]
    assert cells["ppo"]["values"] == runs
    assert cells["bfg"]["pct_ceiling"] is None  # no ceiling under the variant in this config
    # a flip is a claim that holds in some problem under one protocol and fails under the other
    for k in variant["flips"]:
        d, v = default["verdicts"][k]["problems"], variant["verdicts"][k]["problems"]
        assert any({reading(d[p]), reading(q)} == {"holds", "fails"}
                   for p, q in v.items() if p in d), k
    # a claim judged problem by problem says in how many it holds, as its evidence does
    counted = [(v["held"], v["lines"][-1]) for p in summary["protocols"]
               for v in p["verdicts"].values() if v["held"] is not None]
    assert counted and all(line.startswith(f"holds in {h} of {n} problems judged")
                           for (h, n), line in counted)
    table = _page(reader, "Sensitivity: the key cells")
    flips = _page(reader, "Sensitivity: which")
    assert "Sensitivity" in table and "joint-0.8" in table
    assert f"{cells['bfg']['mean']:.2f}" in table
    assert f"{cells['bgps:0.1']['mean']:.2f}" in table
    assert "which of the paper's verdicts flip" in flips and "joint limit 0.8 rad" in table
    held = default["verdicts"]["1"]["held"]  # claim 1, judged on the one problem here
    assert held[1] == 1 and f"{held[0]}/{held[1]}" in flips


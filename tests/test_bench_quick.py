"""The quick grid for real, trimmed to the test budget: one swimmer and task, every method (the
paper's and the fair fight's library learners), two action ranges, two seeds, one PPO update per
trial (SAC and TD3: 2048 steps of their random warm-up). The run is interrupted with Ctrl-C once a
few trials have finished, then resumed; the report is built from the result.

Trimmed from configs/quick.toml (same methods and pipeline, fewer cells) so that the whole file
stays within about two minutes on the 2-core machine; ``swimbench bench configs/quick.toml`` is
the full demo.
"""

import json
import os
import signal
import subprocess
import time
from types import SimpleNamespace

import numpy as np
import pytest
from benchutil import bench_command, run_bench, write_config
from pypdf import PdfReader

from swimbench.reports.report import write_report
from swimbench.reports.results import load_results
from swimbench.reports.table import build_table

#: populations of two: a population's trials finish together, and larger ones would finish the
#: grid in a few bursts, too few to interrupt between
LEARN = dict(steps=2048, eval_every=2048, checkpoint_every=1024, action_ranges=[0.3, 0.1],
             population_size=2)
OPTIMISE = dict(sweep=[1, 2, 3], starts=1)


def _metrics_files(out):
    return sorted(out.glob("runs/*/*/seed*/metrics.json"))


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """Run the trimmed grid: Ctrl-C after three learning runs finish, then run it again."""
    base = tmp_path_factory.mktemp("quick")
    config = write_config(base / "quick-test.toml", name="quick-test", swimmers=["low"],
                          tasks=["distance"], seeds=2, learn=LEARN, optimise=OPTIMISE)
    out = base / "results"
    proc = subprocess.Popen(bench_command(config, out, "--workers", "2"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 240
    while proc.poll() is None and time.monotonic() < deadline and len(_metrics_files(out)) < 3:
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C sends: the whole process group
    stdout, stderr = proc.communicate(timeout=60)
    before = {p: p.stat().st_mtime_ns for p in _metrics_files(out)}
    interrupted = build_table(load_results(out))
    second = run_bench(config, out, "--workers", "2")
    return SimpleNamespace(out=out, config=config, first=(proc.returncode, stdout, stderr),
                           before=before, interrupted=interrupted, second=second)


def test_interrupted_bench_resumes_without_redoing_finished_trials(quick):
    code, stdout, stderr = quick.first
    assert code == 130, stderr
    assert "interrupted" in stderr and "run the same command again" in stderr
    assert "estimated time" in stdout
    # seeds x (PPO, phase-DDPG, PPO-tuned, SAC, TD3; BGPS, BGPS-opt, BGPS-tuned at two ranges)
    total = 2 * (5 + 3 * 2)
    assert 3 <= len(quick.before) < total, "the interrupt came too late to test resuming"
    # nothing half-done was counted: the table after the interrupt has exactly the finished runs
    learned = [c for c in quick.interrupted if c.planned > 1]
    assert sum(len(c.values) for c in learned) == len(quick.before)
    assert quick.second.returncode == 0, quick.second.stderr
    assert f"learn {total} ({len(quick.before)} done)" in quick.second.stdout
    after = {p: p.stat().st_mtime_ns for p in _metrics_files(quick.out)}
    assert len(after) == total
    assert all(after[p] == mtime for p, mtime in quick.before.items())
    bench = json.loads((quick.out / "bench.json").read_text())
    assert [s["interrupted"] for s in bench["sessions"]] == [True, False]
    # the bench trained its trials as populations of two (which trials pair up depends on when
    # the interrupt came; the pairing itself: test_bench_config)
    sizes = [json.loads(p.read_text())["population_size"] for p in _metrics_files(quick.out)]
    assert set(sizes) <= {1, 2} and sizes.count(2) >= 4


def test_rerun_of_a_finished_bench_does_nothing(quick):
    assert quick.second.returncode == 0
    third = run_bench(quick.config, quick.out, "--workers", "2")
    assert third.returncode == 0, third.stderr
    assert "estimated time: 0 min 00 s" in third.stdout
    assert "[1/" not in third.stdout  # no job ran


def test_report_from_the_run(quick, tmp_path):
    pdf_path = tmp_path / "report.pdf"
    written = write_report(quick.out, pdf_path)
    assert written == [pdf_path, tmp_path / "report-table1.json", tmp_path / "report-table1.csv"]
    assert not list(tmp_path.glob(".*part*"))
    reader = PdfReader(pdf_path)
    assert len(reader.pages) == 9
    table_text = reader.pages[2].extract_text()
    # every cell ran: "not run" appears only in the footnote that explains it
    assert "Table 1" in table_text and table_text.count("not run") == 1
    # every mean in the table, recomputed from the result files themselves
    expected = {}
    for run in quick.out.glob("runs/low-distance/*"):
        values = [json.loads(m.read_text())["final_return"] for m in run.glob("seed*/metrics.json")]
        expected[run.name] = np.mean(values)
    for method in ("bfg", "optimal"):
        path = quick.out / "evaluations" / f"{method}-low-distance.json"
        expected[method] = json.loads(path.read_text())["return"]
    expected["ceiling"] = json.loads(
        (quick.out / "optimise" / "ceiling-low-distance.json").read_text())["return"]
    assert len(expected) == 2 + 5 + 3 * 2 + 1
    for name, value in expected.items():
        assert f"{value:.2f}" in table_text, (name, value)
    assert "paper 111.05" in table_text and "paper 130.8" in table_text
    cells = json.loads((tmp_path / "report-table1.json").read_text())["cells"]
    by_method = {c["method"].replace(":", "-r"): c for c in cells}
    for name, value in expected.items():
        if name != "ceiling":
            assert by_method[name]["mean"] == pytest.approx(value)
    # the quick config's single start is below the converged default: the page says so
    assert "NOT converged" in reader.pages[5].extract_text()
    verdict_text = reader.pages[7].extract_text()
    assert verdict_text.count("REPRODUCED") + verdict_text.count("CANNOT BE JUDGED") == 3
    further = reader.pages[8].extract_text()
    assert "Verdicts (continued)" in further
    assert all(f"{k}. " in further for k in range(4, 10))  # claims 4-9, numbered on
    assert further.count("REPRODUCED") + further.count("CANNOT BE JUDGED") == 6


def test_report_prints_not_run_for_a_missing_cell(quick, tmp_path):
    import shutil

    copy = tmp_path / "results"
    shutil.copytree(quick.out, copy)
    for metrics in copy.glob("runs/low-distance/ppo/seed*/metrics.json"):
        metrics.unlink()  # as if PPO had never finished
    write_report(copy, tmp_path / "r.pdf")
    text = PdfReader(tmp_path / "r.pdf").pages[2].extract_text()
    assert text.count("not run") == 2  # the PPO cell and the footnote
    cells = json.loads((tmp_path / "r-table1.json").read_text())["cells"]
    ppo = next(c for c in cells if c["method"] == "ppo")
    assert ppo["status"] == "not run" and ppo["mean"] is None and ppo["values"] == []

"""``swimbench bench`` on a gait-only grid (no learning, no optimisation): the real runner, the
real environment, fast. Resuming, the results lock and the config guard."""

import json
import subprocess
import sys

from benchutil import run_bench, write_config

from swimbench.protocol import PAPER_BFG


def test_gait_only_bench_writes_evaluations_then_skips_them(tmp_path):
    config = write_config(tmp_path / "gaits.toml", name="gaits", methods=["bfg"], seeds=1,
                          optimise={"sweep": [], "ceiling": False})
    out = tmp_path / "out"
    first = run_bench(config, out, "--workers", "2")
    assert first.returncode == 0, first.stderr
    assert "evaluate 4 (0 done)" in first.stdout and "estimated time" in first.stdout
    files = sorted((out / "evaluations").glob("bfg-*.json"))
    assert len(files) == 4
    for path in files:
        record = json.loads(path.read_text())
        # the distance scale is calibrated to the paper's BFG distance return
        if record["task"] == "distance":
            assert abs(record["return"] - PAPER_BFG[record["swimmer"]]["distance"]) < 1e-6
        else:  # the energy return lands within about 1 % of the paper's
            paper = PAPER_BFG[record["swimmer"]]["energy"]
            assert abs(record["return"] - paper) < 0.01 * paper
    mtimes = {p: p.stat().st_mtime_ns for p in files}
    second = run_bench(config, out, "--workers", "2")
    assert second.returncode == 0, second.stderr
    assert "evaluate 4 (4 done)" in second.stdout
    assert {p: p.stat().st_mtime_ns for p in files} == mtimes
    bench = json.loads((out / "bench.json").read_text())
    assert [s["jobs_run"] for s in bench["sessions"]] == [4, 0]


def test_results_of_another_config_are_refused(tmp_path):
    out = tmp_path / "out"
    config = write_config(tmp_path / "a.toml", name="a", methods=["bfg"], seeds=1,
                          swimmers=["low"], tasks=["distance"],
                          optimise={"sweep": [], "ceiling": False})
    assert run_bench(config, out).returncode == 0  # (a dry run writes nothing to refuse by)
    other = write_config(tmp_path / "b.toml", name="a", methods=["bfg"], seeds=1,
                         swimmers=["low", "high"], tasks=["distance"],
                         optimise={"sweep": [], "ceiling": False})
    result = run_bench(other, out, "--dry-run")
    assert result.returncode == 2
    assert "different config" in result.stderr and "swimmers" in result.stderr
    assert "Traceback" not in result.stderr


def test_local_backend_does_not_import_ray(tmp_path):
    config = write_config(tmp_path / "a.toml", name="a", methods=["bfg"], seeds=1,
                          swimmers=["low"], tasks=["distance"],
                          optimise={"sweep": [], "ceiling": False})
    code = (f"import sys; from swimbench.cli import main; "
            f"code = main(['bench', {str(config)!r}, '--out', {str(tmp_path / 'out')!r}]); "
            f"assert code == 0; assert 'ray' not in sys.modules, 'ray was imported'")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr

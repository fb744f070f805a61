"""Out-of-tree plug-ins: the example of docs/plugins.md, taken from that page, installed into a
temporary folder with its entry points (a ``.dist-info`` that ``importlib.metadata`` finds on
``sys.path``, as pip would write it), then used through the command line like a built-in method:
``learn``, ``evaluate``, ``score`` and a bench grid with its report table."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "plugins.md"


@pytest.fixture(scope="module")
def plugin(tmp_path_factory):
    """The page's package, installed: its module and its entry points."""
    text = PAGE.read_text()
    module = re.search(r"```python\n# swimbench_a2c.py\n(.*?)```", text, re.S).group(1)
    toml = re.search(r"```toml\n(.*?)```", text, re.S).group(1)
    site = tmp_path_factory.mktemp("site")
    (site / "swimbench_a2c.py").write_text(module)
    info = site / "swimbench_a2c-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: swimbench-a2c\nVersion: 0.1\n")
    groups = re.findall(r'\[project\.entry-points\."([^"]+)"\]\n(.*?)(?:\n\n|\Z)', toml, re.S)
    assert [g for g, _ in groups] == ["swimbench.learners", "swimbench.controllers"]
    (info / "entry_points.txt").write_text(
        "".join(f"[{g}]\n{body.replace(chr(34), '')}\n\n" for g, body in groups))
    return site


def swimbench(site, *args, cwd):
    env = {**os.environ, "PYTHONPATH": str(site)}
    return subprocess.run([sys.executable, "-m", "swimbench.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_a_plugin_learner_and_controller_work_like_built_in_ones(plugin, tmp_path):
    run = tmp_path / "a2c"
    done = swimbench(plugin, "learn", "--method", "a2c", "--steps", "64", "--eval-every", "32",
                     "--checkpoint-every", "32", "--no-progress", "--out", str(run), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["hyperparameters"]["algorithm"] == "A2C" and metrics["steps"] == 64
    shown = swimbench(plugin, "evaluate", str(run), cwd=tmp_path)
    assert f"return {metrics['final_return']:.4f}" in shown.stdout, shown.stderr
    for target in ("square", "swimbench_a2c:square"):  # by its id, and as a Python callable
        scored = swimbench(plugin, "score", target, "--swimmer", "low", "--task", "distance",
                           "--results", str(ROOT / "published" / "paper"), cwd=tmp_path)
        assert scored.returncode == 0 and "rank" in scored.stdout, scored.stderr
    helped = swimbench(plugin, "learn", "--help", cwd=tmp_path)
    assert "a2c" in helped.stdout


def test_a_bench_grid_takes_them(plugin, tmp_path):
    config = tmp_path / "plugin.toml"
    config.write_text('name = "plugin"\nswimmers = ["low"]\ntasks = ["distance"]\nseeds = 1\n'
                      'methods = ["bfg", "square", "a2c"]\n'
                      '[optimise]\nharmonics = 1\nsweep = []\nstarts = 1\nceiling = false\n'
                      'ceiling_from_policies = false\n'
                      '[learn]\nsteps = 64\neval_every = 32\naction_ranges = [0.15]\n')
    out = tmp_path / "results"
    done = swimbench(plugin, "bench", str(config), "--out", str(out), "--workers", "1",
                     cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert (out / "evaluations" / "square-low-distance.json").is_file()
    assert (out / "runs" / "low-distance" / "a2c" / "seed0" / "metrics.json").is_file()
    reported = swimbench(plugin, "report", str(out), "-o", str(tmp_path / "r.pdf"), cwd=tmp_path)
    assert reported.returncode == 0, reported.stderr
    cells = json.loads((tmp_path / "r-table1.json").read_text())["cells"]
    assert [c["label"] for c in cells] == ["BFG", "A2C", "Square"]  # in the records' order
    assert all(c["mean"] is not None for c in cells)


def test_a_broken_plugin_is_one_line(tmp_path):
    site = tmp_path / "site"
    info = site / "broken-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[swimbench.learners]\nbroken = nosuchmodule:X\n")
    done = swimbench(site, "learn", "--method", "ppo", "--steps", "10", cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "entry point 'broken'" in done.stderr

"""``swimbench bench --backend ray`` against a local Ray instance (``ray.init()``), on a trimmed
quick config. Skipped where the optional ``ray`` extra is not installed."""

import importlib.util
import json

import pytest
from benchutil import run_bench, write_config

pytestmark = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                                reason="Ray is not installed (pip install 'swimbench[ray]')")


def test_ray_backend_runs_the_same_trials(tmp_path):
    config = write_config(tmp_path / "ray.toml", name="ray-test", swimmers=["low"],
                          tasks=["distance"], seeds=1, methods=["bfg", "ppo", "bgps"],
                          learn=dict(steps=2048, eval_every=1024, action_ranges=[0.1]),
                          optimise=dict(sweep=[], ceiling=False))
    out = tmp_path / "results"
    result = run_bench(config, out, "--backend", "ray", "--workers", "2")
    assert result.returncode == 0, result.stderr
    assert "on 2 ray worker(s)" in result.stdout
    metrics = sorted(out.glob("runs/low-distance/*/seed0/metrics.json"))
    assert [m.parent.parent.name for m in metrics] == ["bgps-r0.1", "ppo"]
    for path in metrics:
        data = json.loads(path.read_text())
        assert data["steps"] == 2048 and data["config"]["swimmer"] == "low"
    bench = json.loads((out / "bench.json").read_text())
    assert bench["sessions"][-1]["backend"] == "ray"


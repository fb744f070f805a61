"""The core CLI: evaluate and plot, and its handling of bad input."""

import json
import subprocess
import sys

import pytest

from swimbench.cli import main
from swimbench.protocol import PAPER_BFG
from swimbench.gaits import bfg


def run(*args):
    return subprocess.run([sys.executable, "-m", "swimbench.cli", *args], capture_output=True,
                          text=True)


def test_evaluate_bfg_prints_return_distance_and_penalty(capsys):
    assert main(["evaluate", "bfg", "--swimmer", "low", "--task", "energy"]) == 0
    out = capsys.readouterr().out
    assert "return" in out and "distance" in out and "penalty" in out


def test_evaluate_json_and_gait_file_agree(tmp_path, capsys):
    gait_file = tmp_path / "bfg.json"
    bfg().save(gait_file)
    out_file = tmp_path / "result.json"
    assert main(["evaluate", str(gait_file), "--swimmer", "high", "--json", str(out_file)]) == 0
    from_file = json.loads(out_file.read_text())
    assert main(["evaluate", "bfg", "--swimmer", "high", "--json"]) == 0
    from_stdout = json.loads(capsys.readouterr().out.split("\n", 1)[1])
    assert from_file["return"] == from_stdout["return"] == pytest.approx(PAPER_BFG["high"]["distance"])
    assert set(from_file) >= {"return", "distance_m", "penalty"}


@pytest.mark.parametrize("args, message", [
    (["evaluate", "bfg", "--swimmer", "medium"], "invalid choice"),
    (["evaluate", "bfg", "--task", "speed"], "invalid choice"),
    (["evaluate", "missing.json"], "no such gait file"),
    (["plot", "curvature", "-o", "x.png", "--alpha-max", "-1"], "positive"),
])
def test_bad_input_gives_one_line_and_exit_code_2(args, message, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "swimbench.cli", *args], capture_output=True,
                          text=True, cwd=tmp_path)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr


def test_not_a_gait_file_is_refused(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"hello": 1}))
    proc = run("evaluate", str(bad))
    assert proc.returncode == 2 and "not a gait" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("kind", ["curvature", "connection"])
def test_plot_writes_an_image(kind, tmp_path):
    out = tmp_path / "maps" / f"{kind}.png"
    assert main(["plot", kind, "--swimmer", "high", "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(out.parent.glob(".*part*"))


def test_help_is_available_everywhere():
    for args in (["--help"], ["evaluate", "--help"], ["plot", "--help"]):
        proc = run(*args)
        assert proc.returncode == 0 and "usage" in proc.stdout

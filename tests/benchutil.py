"""Helpers for the bench and report tests: write a config derived from configs/quick.toml, and
run ``swimbench bench`` as a user would (a subprocess)."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _toml_value(value) -> str:
    if isinstance(value, dict):  # an inline table; keys quoted (a name may hold a dot)
        return "{ " + ", ".join(f"{_toml_value(k)} = {_toml_value(v)}"
                                for k, v in value.items()) + " }"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return "[" + ", ".join(_toml_value(v) for v in value) + "]"


def base_section(table: str, base: str = "quick.toml") -> dict:
    """One table of configs/BASE, e.g. quick.toml's ``[robustness]``."""
    return dict(tomllib.loads((CONFIGS / base).read_text())[table])


def write_config(path: Path, base: str = "quick.toml", **changes) -> Path:
    """configs/BASE with top-level keys replaced and tables updated (``learn={...}``), without
    the robustness track unless ``robustness={...}`` gives its whole section, and without BASE's
    ``[sensitivity]`` (its protocol variants) unless ``sensitivity={...}`` is given: a test runs
    them only where it asks for them."""
    data = tomllib.loads((CONFIGS / base).read_text())
    data.pop("robustness", None)
    data.pop("sensitivity", None)
    for key, value in changes.items():
        if isinstance(value, dict):
            data.setdefault(key, {}).update(value)
        else:
            data[key] = value
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, table in data.items():
        if isinstance(table, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in table.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def bench_command(config: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "swimbench.cli", "bench", str(config), "--out", str(out),
            *extra]


def run_bench(config: Path, out: Path, *extra: str, timeout: float = 600):
    return subprocess.run(bench_command(config, out, *extra), capture_output=True, text=True,
                          timeout=timeout)

"""Result files: atomic writes, reading JSON and CSV back, and provenance.

Every result is written to a temporary file in the destination folder and renamed into place, so an
interrupted run never leaves a half-written file under a finished name.
"""

from __future__ import annotations

import csv
import json
import os
import platform
import tempfile
from importlib import metadata
from pathlib import Path

import numpy as np

PACKAGES = ("swimbench", "casadi", "numpy", "scipy", "gymnasium", "stable-baselines3",
            "sb3-contrib", "torch", "matplotlib")


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; results are meant to be shared
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode())


def write_json(path, data) -> Path:
    """Write ``data`` as indented JSON, atomically. NaN and infinity are refused, not written."""
    return atomic_write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


def read_json(path):
    """A JSON file's contents. A missing file raises FileNotFoundError; a file that is not valid
    JSON (swimbench never leaves one: its writes are atomic) raises ValueError naming the file."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not a valid JSON file ({err}); it was not written by "
                         f"swimbench (or was damaged): remove it to redo its work") from None


def read_user_json(path):
    """A JSON file a user may have written by hand (a gait, a config): its contents, or a
    ValueError naming the file and where its JSON is broken. A missing file raises
    FileNotFoundError."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON: {err.msg} at line {err.lineno}, column "
                         f"{err.colno}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text (JSON) file") from None


def read_columns(path) -> dict[str, np.ndarray] | None:
    """A CSV file of numeric columns with a header row (e.g. a run's curve.csv) as one array per
    column, or None if the file is missing or has no rows."""
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except FileNotFoundError:
        return None
    if not rows:
        return None
    return {key: np.array([float(r[key]) for r in rows]) for key in rows[0]}


def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one): float results can differ
    in their last digits between CPU models, so every result records it."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def versions() -> dict[str, str]:
    """Versions of the packages that determine a result, plus Python, the platform and the CPU
    model."""
    found = {"python": platform.python_version(), "platform": platform.platform(),
             "cpu": cpu_model()}
    for name in PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = "not installed"
    return found

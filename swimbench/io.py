"""Result files: atomic writes, reading JSON and CSV back, and provenance.

Every result is written to a temporary file in the destination folder and renamed into place, so an
interrupted run never leaves a half-written file under a finished name.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import importlib.util
import json
import os
import platform
import subprocess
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


#: the swimbench packages whose source decides a result: the core and its four layers
SOURCE_PACKAGES = ("swimbench", "swimbench.optim", "swimbench.rl", "swimbench.bench",
                   "swimbench.reports")


@functools.lru_cache(maxsize=1)
def source_fingerprint() -> str:
    """SHA-256 (hex, first 16 digits) of swimbench's own source as installed: every ``.py`` and
    ``.c`` file of its packages, by relative path and content. Two results with the same
    fingerprint were computed by the same code, whether or not it came from a git checkout."""
    digest = hashlib.sha256()
    for name in SOURCE_PACKAGES:
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.submodule_search_locations:
            continue
        root = Path(next(iter(spec.submodule_search_locations)))
        for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".c")
                           and "__pycache__" not in p.parts):
            if name == "swimbench" and path.relative_to(root).parts[0] in (
                    "optim", "rl", "bench", "reports"):
                continue  # a layer's own entry covers it (an installed copy nests them here)
            digest.update(f"{name}/{path.relative_to(root).as_posix()}\0".encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def source_commit() -> str | None:
    """The git commit of the checkout swimbench runs from, with ``+dirty`` when its tracked
    files differ from it; None for an installed copy (no git checkout around it)."""
    root = Path(__file__).resolve().parents[1]
    try:
        top = subprocess.run(["git", "-C", str(root), "rev-parse", "--show-toplevel"],
                             capture_output=True, text=True, timeout=10)
        if top.returncode != 0 or Path(top.stdout.strip()).resolve() != root:
            return None  # not a checkout of swimbench (e.g. an install inside someone's repo)
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                "--untracked-files=no", "--", "swimbench", "optim", "rl",
                                "bench", "reports"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def versions() -> dict[str, str]:
    """Versions of the packages that determine a result, plus Python, the platform, the CPU
    model and swimbench's own source (its fingerprint, and the git commit where there is one)."""
    found = {"python": platform.python_version(), "platform": platform.platform(),
             "cpu": cpu_model(), "source": source_fingerprint(), "commit": source_commit()}
    for name in PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = "not installed"
    return found

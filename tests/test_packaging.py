"""The distribution: subpackages land under the swimbench namespace in a wheel and an editable install."""

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_editable_install_imports_the_namespaced_subpackages():
    import swimbench.optim
    import swimbench.reports
    import swimbench.rl

    for module, folder in ((swimbench.optim, "optim"), (swimbench.rl, "rl"),
                           (swimbench.reports, "reports")):
        assert Path(module.__file__).parent == ROOT / folder


def test_python_dash_m_swimbench_is_the_command_line():
    """``python -m swimbench`` runs the ``swimbench`` command (the report runs its animation so),
    with its exit codes."""
    import swimbench

    done = subprocess.run([sys.executable, "-m", "swimbench", "--version"], capture_output=True,
                          text=True)
    assert done.returncode == 0 and done.stdout.strip() == f"swimbench {swimbench.__version__}"
    bad = subprocess.run([sys.executable, "-m", "swimbench", "evaluate", "no-such-gait"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.startswith("swimbench: error: no-such-gait")


def test_wheel_holds_the_subpackages_under_swimbench(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                           "-w", str(tmp_path), str(ROOT)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    wheel = next(tmp_path.glob("swimbench-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for package in ("swimbench", "swimbench/optim", "swimbench/rl", "swimbench/reports"):
        assert f"{package}/__init__.py" in names
    assert not any(n.startswith(("optim/", "rl/", "reports/")) for n in names)


def test_every_result_records_the_source_that_computed_it(tmp_path):
    """versions() carries swimbench's source fingerprint (and its commit from a checkout): an
    installed copy of the same files (the layers nested in the package, as a wheel has them)
    shares it, and a change to one file changes it."""
    import shutil

    from swimbench.io import source_fingerprint, versions

    record = versions()
    assert record["source"] == source_fingerprint() and len(record["source"]) == 16
    assert record["commit"] is None or len(record["commit"].split("+")[0]) == 40
    root = Path(__file__).resolve().parents[1]
    copy = tmp_path / "site"
    shutil.copytree(root / "swimbench", copy / "swimbench",
                    ignore=shutil.ignore_patterns("__pycache__"))
    for layer in ("optim", "rl", "bench", "reports"):
        shutil.copytree(root / layer, copy / "swimbench" / layer,
                        ignore=shutil.ignore_patterns("__pycache__"))
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import swimbench.io as io; "
            "import swimbench.rl as rl; print(io.__file__, rl.__file__, io.source_fingerprint())")

    def fingerprint_of(tree):
        done = subprocess.run([sys.executable, "-c", code, str(tree)], capture_output=True,
                              text=True, check=True)
        *where, value = done.stdout.split()
        assert all(w.startswith(str(tree)) for w in where)  # the copy's own package was read
        return value
    assert fingerprint_of(copy) == source_fingerprint()
    ppo = copy / "swimbench" / "rl" / "ppo.py"
    ppo.write_text(ppo.read_text() + "\n# changed\n")
    assert fingerprint_of(copy) != source_fingerprint()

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


def test_wheel_holds_the_subpackages_under_swimbench(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                           "-w", str(tmp_path), str(ROOT)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    wheel = next(tmp_path.glob("swimbench-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for package in ("swimbench", "swimbench/optim", "swimbench/rl", "swimbench/reports"):
        assert f"{package}/__init__.py" in names
    assert not any(n.startswith(("optim/", "rl/", "reports/")) for n in names)

"""Run every ``benchmarks/bench_*.py`` in turn (each in its own process), or the ones named.

``python benchmarks/run.py [core optim ppo ...]``; results go to ``benchmarks/results/*.json``.
"""

import subprocess
import sys
from pathlib import Path

here = Path(__file__).parent
names = sys.argv[1:] or sorted(p.stem[len("bench_"):] for p in here.glob("bench_*.py"))
failed = []
for name in names:
    print(f"== {name}", flush=True)
    if subprocess.run([sys.executable, str(here / f"bench_{name}.py")]).returncode:
        failed.append(name)
sys.exit(f"failed: {', '.join(failed)}" if failed else 0)

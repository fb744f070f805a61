"""The published numbers the report sets ours beside: Table 1 of Hu & Dear, "Guided Deep
Reinforcement Learning for Articulated Swimming Robots" (one trial per cell, returns of the learned
policy after 2.5 M steps). Keys are this project's method ids (see :mod:`swimbench.bench.layout`);
the paper has no Optimal-N gait and no BGPS on it, so those cells are absent.
"""

from __future__ import annotations

from swimbench import methods as registry
from swimbench.bench.config import LearnSettings

#: Table 1's columns: BFG, PPO, phase-DDPG and BGPS at the paper's five action ranges
PAPER_METHODS = (registry.BFG.id, registry.PPO.id, registry.PHASE_DDPG.id,
                 *(registry.BGPS.column(r) for r in LearnSettings().action_ranges))

#: swimmer -> task -> method id -> return. Transcribed from the paper's LaTeX table.
TABLE1 = {
    "low": {
        "distance": dict(zip(PAPER_METHODS, (111.05, 31.79, 1.14, 32.08, 39.39, 117.6, 133.3,
                                             130.8))),
        "energy": dict(zip(PAPER_METHODS, (75.08, 28.58, 0.08, 21.63, 15.61, 29.88, 37.58,
                                           85.22))),
    },
    "high": {
        "distance": dict(zip(PAPER_METHODS, (94.71, 19.73, 13.27, 122.8, 116.5, 141.8, 126.2,
                                             121.4))),
        "energy": dict(zip(PAPER_METHODS, (58.75, 13.20, 9.62, 9.04, 9.47, 72.87, 77.31, 76.47))),
    },
}


def paper_value(swimmer: str, task: str, method_id: str) -> float | None:
    """The paper's return for one cell, or None where the paper has no such cell."""
    return TABLE1.get(swimmer, {}).get(task, {}).get(method_id)

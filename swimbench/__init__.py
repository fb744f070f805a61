"""swimbench: trajectory optimisation against reinforcement learning on articulated swimmers.

The core: swimmer models (:mod:`swimbench.model`), compiled kernels (:mod:`swimbench.kernels`),
geometry (:mod:`swimbench.geometry`), gaits (:mod:`swimbench.gaits`), the protocol step
(:mod:`swimbench.dynamics`), the environments (:mod:`swimbench.env`, :mod:`swimbench.vec_env`) and the
CLI (:mod:`swimbench.cli`). Importing it registers ``swimbench/Swimmer-v0`` with Gymnasium.
"""

from importlib import metadata

import gymnasium as gym

from swimbench.gaits import FourierGait, GaitPolicy, bfg
from swimbench.model import Swimmer, make_swimmer
from swimbench.protocol import EPISODE_STEPS

try:
    __version__ = metadata.version("swimbench")
except metadata.PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0+unknown"

if "swimbench/Swimmer-v0" not in gym.registry:
    # the protocol's episode length lives in the spec, as Gymnasium users expect; the environment
    # made from it has no limit of its own, so that max_episode_steps=N is honoured
    gym.register(id="swimbench/Swimmer-v0", entry_point="swimbench.env:SwimmerEnv",
                 vector_entry_point="swimbench.vector:SwimmerVectorEnv",
                 max_episode_steps=EPISODE_STEPS, kwargs={"max_steps": None})

__all__ = ["FourierGait", "GaitPolicy", "Swimmer", "bfg", "make_swimmer", "score"]


def __getattr__(name: str):
    """``swimbench.score``, :func:`swimbench.scoring.score`, imported when first used (it sits
    above the layers, which the core does not import)."""
    if name == "score":
        from swimbench.scoring import score  # the layer above the core: see the docstring

        return score
    raise AttributeError(f"module 'swimbench' has no attribute {name!r}")

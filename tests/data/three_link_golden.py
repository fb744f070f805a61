"""Writes ``three_link_golden.json``: the three-link swimmer's numbers as the code computed them
before it took N links (commit 1428665), for ``tests/test_links.py``.

Run once, at that commit, with ``python tests/data/three_link_golden.py``; never again: the file is
the record of what the three-link code did, and the tests hold today's code to it bit for bit
(floats as ``float.hex``, arrays as the SHA-256 of their float64 bytes). Every call here uses the
three-link defaults, so it runs unchanged on later code; ``--check`` compares instead of writing.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import casadi as ca
import numpy as np

from swimbench.dynamics import distance_scale
from swimbench.env import SwimmerEnv
from swimbench.evaluation import run_episode
from swimbench.gaits import FourierGait, GaitPolicy, bfg
from swimbench.kernels import for_swimmer
from swimbench.model import make_swimmer
from swimbench.optim import ceiling, fourier
from swimbench.optim.problem import Problem, Settings, Transcription, coarsened, step_functions
from swimbench.vec_env import SwimmerVecEnv

OUT = Path(__file__).with_name("three_link_golden.json")
PROBLEMS = [(f, t) for f in ("low", "high") for t in ("distance", "energy")]
#: the problems whose NLPs are digested: both fluids and both tasks between them
NLP_PROBLEMS = ("low-energy", "high-distance")


def digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes())
    return h.hexdigest()


def env_numbers() -> dict:
    out = {}
    rng = np.random.default_rng(29)
    actions = rng.uniform(-1.6, 1.6, (300, 2))  # beyond the speed limit, into the joint limits
    for fluid, task in PROBLEMS:
        key = f"{fluid}-{task}"
        bfg_run = run_episode(GaitPolicy(bfg()), fluid, task, record=True)
        out[f"bfg {key} return"] = float(bfg_run["return"]).hex()
        out[f"bfg {key} episode"] = digest(bfg_run["observations"], bfg_run["actions"],
                                           bfg_run["poses"])
        env = SwimmerEnv(fluid, task)
        obs, _ = env.reset(seed=0)
        seen, rewards, applied = [obs], [], []
        for a in actions:
            obs, r, _, _, info = env.step(a)
            seen.append(obs)
            rewards.append(r)
            applied.append(info["applied_action"])
        out[f"random {key} env"] = digest(seen, rewards, applied)
        vec = SwimmerVecEnv(3, fluid, task, max_steps=40)
        seen = [vec.reset()]
        for k in range(100):  # across two truncations
            vec.step_async(actions[k:k + 3])
            obs, r, dones, infos = vec.step_wait()
            seen += [obs, r, vec.last_applied_action]
        out[f"random {key} vec_env"] = digest(*seen)
        perturbed = SwimmerEnv(fluid, task, perturbation={"start": 0.5, "action_noise": 0.2,
                                                          "mismatch": 0.3, "shove": 0.5},
                               max_steps=300)
        obs, _ = perturbed.reset(seed=7)
        seen = [obs]
        for a in actions:
            obs, r, _, _, _ = perturbed.step(a)
            seen += [obs, [r]]
        out[f"perturbed {key} env"] = digest(*seen)
        out[f"scale {fluid}"] = float(distance_scale(fluid)).hex()
    for fluid in ("low", "high"):
        points = np.random.default_rng(5).uniform(-2, 2, (50, 2))
        k = for_swimmer(make_swimmer(fluid))
        out[f"kernels {fluid}"] = digest(k.connection(points), k.curvature(points))
    return out


def matrices(*values) -> str:
    """The digest of CasADi matrices: each one's sparsity pattern and nonzeros."""
    parts = []
    for v in values:
        rows, cols = v.sparsity().get_triplet()
        parts += [np.asarray(rows, dtype=float), np.asarray(cols, dtype=float),
                  np.asarray(v.nonzeros())]
    return digest(*parts)


def optimiser_numbers() -> dict:
    out = {}
    rng = np.random.default_rng(11)
    for fluid, task in PROBLEMS:
        key = f"{fluid}-{task}"
        problem = Problem(fluid, task)
        out[f"bfg_return {key}"] = float(problem.bfg_return).hex()
        f = step_functions(problem.swimmer)
        z = rng.uniform(-1, 1, (5, 7))
        weights = rng.normal(size=(2, 7))
        out[f"stage {key}"] = digest(*(np.asarray(f["stage"](zk)) for zk in z.T),
                                     *(np.asarray(f["stage_jac"](zk)) for zk in z.T),
                                     *(np.asarray(f["stage_hess"](zk, wk))
                                       for zk, wk in zip(z.T, weights.T)))
        if key not in NLP_PROBLEMS:
            continue
        short = coarsened(problem, 4)
        tr = Transcription(short)
        actions = GaitPolicy(bfg(), short.settings.dt).actions(short.steps)
        x = tr.initial(actions) + rng.normal(0, 1e-2, tr.n)
        lam = rng.normal(size=tr.n_rows)
        d = tr.derivatives
        out[f"ceiling nlp {key}"] = matrices(*d["grad_f"](x, []), *d["jac_g"](x, []),
                                             d["hess_lag"](x, [], 0.7, lam))
        params = fourier.FourierParameters(short, 3)
        guesses = fourier.initial_guesses(params, 4, seed=2)
        out[f"starts {key}"] = digest(*(w for _, w in guesses),
                                      *(fourier.shift_phase(params, w, 1.3) for _, w in guesses),
                                      *(fourier.within_limits(params, 1.4 * w)[0]
                                        for _, w in guesses))
        scanned = [fourier.Scanner(params).scan(w) for _, w in guesses[:2]]
        out[f"scan {key}"] = digest(*(w for w, _ in scanned),
                                    [info["return"] for _, info in scanned])
        out[f"reduced_return {key}"] = float(
            fourier.reduced_return(short, params, scanned[0][0])).hex()
        nlp = fourier.LiftedNLP(params)
        w = scanned[0][0]
        xw = np.r_[nlp.transcription.initial(np.diff(params.shapes(w), axis=0) / short.settings.dt),
                   w]
        lam = rng.normal(size=nlp.transcription.n_rows)
        d = nlp.transcription.derivatives
        out[f"fourier nlp {key}"] = matrices(*d["grad_f"](xw, []), *d["jac_g"](xw, []),
                                             d["hess_lag"](xw, [], 0.7, lam))
    # the box loops depend on the limits and the start only
    out["box loops"] = digest(*(a for _, a in ceiling.box_loops(Problem("low", "distance"))))
    # one real search and one real ceiling, small: IPOPT's path is a function of every bit above
    problem = Problem("low", "energy", Settings(steps=200))
    result = fourier.optimise(problem, 2, starts=2, refine=0, ipopt={"max_iter": 30})
    out["fourier search low-energy"] = [float(result["return"]).hex(),
                                        float(result["objective"]).hex(),
                                        digest([np.nan if r is None else r
                                                for r in result["starts"]["returns"]])]
    top = ceiling.optimise(problem, [FourierGait.from_dict(result["gait"])],
                           ipopt={"max_iter": 40})
    out["ceiling low-energy"] = [float(top["return"]).hex(), digest(top["actions"])]
    return out


def main(argv) -> int:
    numbers = {**env_numbers(), **optimiser_numbers()}
    if "--check" in argv:
        golden = json.loads(OUT.read_text())
        bad = [k for k in golden if golden[k] != numbers.get(k)]
        print("differ:", bad or "none")
        return 1 if bad else 0
    OUT.write_text(json.dumps(numbers, indent=1, sort_keys=True) + "\n")
    print(f"wrote {OUT}: {len(numbers)} numbers")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

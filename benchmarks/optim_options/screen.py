"""Pilot (issue 9): IPOPT after 10, 25 and 200 iterations from each start; is a short solve a
screen? Writes SWIMMER-TASK.json in the current folder. Summarised in
benchmarks/results/optim_search_options.json."""
import sys, json, time, multiprocessing as mp
import numpy as np
from swimbench.optim import fourier
from swimbench.optim.problem import Problem
sw, task, K = sys.argv[1], sys.argv[2], int(sys.argv[3])
problem = Problem(sw, task)
params = fourier.FourierParameters(problem, 3)
guesses = fourier.initial_guesses(params, K, 0)
nlps = {it: fourier.LiftedNLP(params, {"max_iter": it}) for it in (10, 25, 200)}
def score(w):
    r = fourier.replay(problem, params.to_gait(w)); return r["return"]
def one(j):
    out = {}
    w0 = guesses[j][1]
    out["start"] = score(w0)
    for it, nlp in nlps.items():
        t = time.perf_counter(); w, st = nlp.solve(w0)
        out[it] = (score(w), st["iterations"], time.perf_counter() - t, st["success"])
    return out
with mp.get_context("fork").Pool(2) as pool:
    res = pool.map(one, range(len(guesses)))
json.dump(res, open(f"{sw}-{task}.json", "w"))
for j, r in enumerate(res):
    print(j, f"{r['start']:8.2f}", *(f"{it}:{r[it][0]:8.2f}/{r[it][1]:3d}/{r[it][2]:5.2f}" for it in (10, 25, 200)))

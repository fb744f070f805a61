"""Pilot (issue 9): omega scan against omega-and-phase scan of every start; does the scanned
return rank the starts? Writes p3-SWIMMER-TASK.json in the current folder."""
import sys, json, time, math, multiprocessing as mp
import numpy as np, casadi as ca
from swimbench.optim import fourier
from swimbench.optim.problem import Problem
sw, task, K = sys.argv[1], sys.argv[2], int(sys.argv[3])
problem = Problem(sw, task); s = problem.settings
N = 3
params = fourier.FourierParameters(problem, N)
guesses = [w for _, w in fourier.initial_guesses(params, K, 1)]
nlp = fourier.LiftedNLP(params)
w = ca.MX.sym("w", params.n); al = params.samples_fn(w)
ret, _, _ = problem.episode_return_expr(al)
vel = (al[:, 1:] - al[:, :-1]) / s.dt
f = ca.Function("f", [w], [ret, ca.mmax(ca.fabs(al)), ca.mmax(ca.fabs(vel))])
def score(w):
    r, amax, vmax = (float(x) for x in f(w))
    return r if (amax <= s.alpha_max and vmax <= s.v_max) else -1e9
def solve(w0):
    w, st = nlp.solve(w0); return (fourier.replay(problem, params.to_gait(w))["return"] if st["success"] else -1e9), st["iterations"]
def rot(wv, phi):
    a = wv[:2*N].reshape(2, N); b = wv[2*N:4*N].reshape(2, N); k = np.arange(1, N+1)
    a2 = a*np.cos(k*phi) + b*np.sin(k*phi); b2 = b*np.cos(k*phi) - a*np.sin(k*phi)
    return np.r_[a2.ravel(), b2.ravel(), wv[-1]]
def scan1(wv):
    best, bw = -1e18, wv
    for fac in np.linspace(0.4, 1.3, 28):
        w2 = wv.copy(); w2[-1] = wv[-1]*fac; sc = score(w2)
        if sc > best: best, bw = sc, w2
    return best, bw
def scan2(wv):
    best, bw = -1e18, wv
    for phi in np.linspace(0, 2*np.pi, 8, endpoint=False):
        b, w2 = scan1(rot(wv, phi))
        if b > best: best, bw = b, w2
    return best, bw
t = time.time(); s1 = [scan1(g) for g in guesses]; t1 = time.time() - t
t = time.time(); s2 = [scan2(g) for g in guesses]; t2 = time.time() - t
with mp.get_context("fork").Pool(2) as pool:
    r1 = pool.map(solve, [w for _, w in s1])
    r2 = pool.map(solve, [w for _, w in s2])
json.dump({"s1": [x for x, _ in s1], "s2": [x for x, _ in s2], "r1": r1, "r2": r2}, open(f"p3-{sw}-{task}.json", "w"))
from scipy.stats import spearmanr
for name, sc, rr, tt in (("omega", s1, r1, t1), ("omega+phase", s2, r2, t2)):
    fin = np.array([x for x, _ in rr]); scr = np.array([x for x, _ in sc])
    its = [i for _, i in rr]
    print(sw, task, name, "scan %.1fs best %.2f median %.2f reached(1e-5) %d, spearman %.2f, mean it %.0f" % (tt, fin.max(), np.median(fin), np.sum(fin >= fin.max()*(1-1e-5)), spearmanr(scr, fin)[0], np.mean(its)))
    for k in (8, 16, 32, 64):
        if k > len(fin): break
        top = np.argsort(scr)[::-1][:k//4]
        print("   first %d: best %.2f; top %d of %d by scan: %.2f" % (k, fin[:k].max(), k//4, k, fin[top[top < k]].max() if np.any(top<k) else -1))

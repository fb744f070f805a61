"""Pilot (issue 9): phase-shifted, mirrored, joint-swapped and omega-hopped copies of the best
three optima, and an omega scan of every start before IPOPT. Prints its findings (kept in
benchmarks/results/optim_search_options.json)."""
import sys, json, time, math, multiprocessing as mp
import numpy as np, casadi as ca
from swimbench.optim import fourier
from swimbench.optim.problem import Problem
sw, task, K = sys.argv[1], sys.argv[2], int(sys.argv[3])
problem = Problem(sw, task); s = problem.settings
N = 3
params = fourier.FourierParameters(problem, N)
guesses = [w for _, w in fourier.initial_guesses(params, K, 0)]
nlp = fourier.LiftedNLP(params)
w = ca.MX.sym("w", params.n); al = params.samples_fn(w)
ret, _, _ = problem.episode_return_expr(al)
vel = (al[:, 1:] - al[:, :-1]) / s.dt
f = ca.Function("f", [w], [ret, ca.mmax(ca.fabs(al)), ca.mmax(ca.fabs(vel))])
def score(w):
    r, amax, vmax = (float(x) for x in f(w))
    return r if (amax <= s.alpha_max and vmax <= s.v_max) else -1e9
def solve(w0):
    w, st = nlp.solve(w0); return w, (fourier.replay(problem, params.to_gait(w))["return"] if st["success"] else -1e9)
T = s.steps * s.dt
def rot(wv, phi):
    a = wv[:2*N].reshape(2, N); b = wv[2*N:4*N].reshape(2, N); k = np.arange(1, N+1)
    a2 = a*np.cos(k*phi) + b*np.sin(k*phi); b2 = b*np.cos(k*phi) - a*np.sin(k*phi)
    return np.r_[a2.ravel(), b2.ravel(), wv[-1]]
def copies(wv):
    out = []
    for phi in (np.pi/2, np.pi, 3*np.pi/2): out.append(("phase%.1f" % phi, rot(wv, phi)))
    a = wv[:2*N].reshape(2, N); b = wv[2*N:4*N].reshape(2, N)
    c = np.asarray(s.alpha0) - a.sum(1)
    def best_phase(a2, b2, target):
        base = np.r_[a2.ravel(), b2.ravel(), wv[-1]]
        phis = np.linspace(0, 2*np.pi, 72, endpoint=False)
        def centre(phi):
            r = rot(base, phi); return np.asarray(s.alpha0) - r[:2*N].reshape(2, N).sum(1)
        phi = min(phis, key=lambda p: np.sum((centre(p) - target)**2)); return rot(base, phi)
    out.append(("mirror", best_phase(-a, -b, -c)))
    out.append(("swaprev", best_phase(a[::-1], -b[::-1], c[::-1])))
    for j in (-2, -1, 1, 2):
        w2 = wv.copy(); w2[-1] = np.clip(wv[-1] + j*2*np.pi/T, fourier.OMEGA_MIN, fourier.omega_max(N, s.dt)); out.append((f"omega{j:+d}", w2))
    return out
def scan(wv):
    best, bw = -1e18, wv
    for fac in np.linspace(0.4, 1.3, 28):
        w2 = wv.copy(); w2[-1] = wv[-1]*fac; sc = score(w2)
        if sc > best: best, bw = sc, w2
    return bw
with mp.get_context("fork").Pool(2) as pool:
    t=time.time(); base = pool.map(solve, guesses); tb=time.time()-t
    rets = [r for _, r in base]
    order = np.argsort(rets)[::-1]
    top = []
    for i in order:
        if all(abs(rets[i]-rets[j]) > 1e-4*abs(rets[i]) for j in top): top.append(i)
        if len(top) == 3: break
    cl = [(i, lab, c) for i in top for lab, c in copies(base[i][0])]
    t=time.time(); cres = pool.map(solve, [c for _, _, c in cl]); tc=time.time()-t
    t=time.time(); scanned = [scan(g) for g in guesses]; ts=time.time()-t
    t=time.time(); sres = pool.map(solve, scanned); tss=time.time()-t
print(sw, task, "baseline best %.2f top %s (%.0fs)" % (max(rets), [round(rets[i],2) for i in top], tb))
for (i, lab, _), (_, r) in zip(cl, cres): print("  copy of %.2f %-10s -> %.2f" % (rets[i], lab, r))
print("copies best %.2f (%.0fs)" % (max(r for _, r in cres), tc))
sr = [r for _, r in sres]
print("omega-scan best %.2f scan %.1fs solve %.0fs; sorted top %s" % (max(sr), ts, tss, sorted(np.round(sr,2))[-5:]))
print("baseline sorted top", sorted(np.round(rets,2))[-5:])

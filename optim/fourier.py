"""Fourier-N optimal gaits: one IPOPT NLP over the coefficients and the frequency, many starts.

The gait (:class:`swimbench.gaits.FourierGait`) is

    alpha_i(t) = c_i0 + sum_{k=1..N} (a_ik cos(k omega t) + b_ik sin(k omega t)),

and the decision variables are w = (a, b, omega), 4N + 1 numbers; the offsets follow from
alpha(0) = alpha0, c_i0 = alpha0_i - sum_k a_ik, so that equality holds exactly rather than to
IPOPT's tolerance. The objective is the environment's episode return of the gait played by
:class:`swimbench.gaits.GaitPolicy` (secant velocities a_k = (alpha(t_{k+1}) - alpha(t_k)) / dt),
computed as in :mod:`swimbench.optim.problem`. Constraints at every step k:
|alpha(t_k)| <= alpha_max (k = 1 .. T) and |a_k| <= v_max (k = 0 .. T-1), ``MARGIN`` inside.
omega is bounded to [OMEGA_MIN, pi / (2 N dt)]: at least a quarter of a period per episode, and
at least four samples per period of the highest harmonic. (The NLP actually solved is the lifted
form below, whose variables include the 2000 shapes and actions; the Fourier rows tie them to w,
and the limits become simple bounds on them.)

**Formulation and Hessian, chosen by measurement** (``benchmarks/bench_optim.py --study``: low
Re, distance, N = 3, the same 8 starts, one process, on this shared 2-core machine at a load
average of about 2.5):

* reduced form (:class:`ReducedNLP`: variables w only, every shape sample and secant velocity a
  constraint row) with L-BFGS: 54-227 iterations per start, 17 ms per iteration (11 of them
  IPOPT's own linear algebra on the 4000 dense constraint rows), 15.1 s in all, best 304.1;
* reduced form with the exact Hessian: 52-92 iterations, but its 13 x 13 Hessian needs 13
  forward-over-reverse sweeps through the 1000 steps, 100-140 ms per iteration: 5-13 s a start;
* lifted form (:class:`LiftedNLP`: the multiple-shooting transcription of
  :class:`swimbench.optim.problem.Transcription` plus the rows alpha_k = F_k(w)) with the exact
  sparse Hessian: 37-107 iterations (one start stopped at ``MAX_ITER``), 26 ms per iteration
  (13 of them IPOPT's, 6 the compiled per-step Hessians), 17.9 s in all, best 322.1.

The lifted exact form is used: for about the same time it reaches better optima. On 7 of the 8
starts it ended at least as high as L-BFGS (on 4 of them 10-25 % higher); the eighth stopped at
``MAX_ITER``. Its Newton steps see the negative curvature that L-BFGS cannot.

**The global search, chosen by measurement.** The problem has many local optima: the end of the
episode cuts the last period at a phase that depends on omega, so the return ripples in omega
with a period of about 2 pi / 40 s = 0.16 rad/s, and the loop's shape has its own basins. With
the eight plain starts of the first version every problem's best came from one start of eight,
and an independent solver found gaits 7-10 % better. The search (:func:`optimise`) is:

1. **Starts** (:func:`initial_guesses`): structured BFG-like loops and random loops,
   alternating, from ``seed``; the starts of a smaller count are the first of a larger one, so a
   study over counts is nested. Warm starts (e.g. the N - 1 optimum, zero-padded: continuation
   in N, :func:`sweep`) are added, as given and scanned.
2. **Coarse scan in omega** (:class:`Scanner`): each start's shape is kept and its frequency
   chosen on a grid of speeds (30-100 % of the speed limit, finer than the ripple) by the exact
   objective, a small fraction of one solve's cost. Measured on the same 32 starts (seed 0),
   the scanned starts ended at 183.0 on the low-Re energy problem against 178.2 unscanned, with
   more starts reaching the top basins; scanning eight phase shifts of each start as well cost
   ten times as much and found no better optimum (103.7 against 104.2 on the high-Re energy
   problem, 64 starts).
3. **Full solves from every start.** Screening by a cheap solve was measured and rejected: a
   10- or 25-iteration IPOPT solve costs about two thirds of a full one (most starts converge
   in 30-80 iterations), and it ranks the starts badly: the starts that reached the best ranked
   11th-32nd of 32 after 10 iterations and 19th-27th after 25 on the low-Re energy and high-Re
   distance problems (Spearman 0.6-0.9 after 25 iterations, -0.1-0.6 after 10), so keeping the
   best quarter would have lost the optimum in two of four problems. The scanned return does not
   rank them either (Spearman about -0.2).
4. **Copies of the best optima** (continuation in phase): the loops of the ``refine`` best
   distinct optima, entered a quarter, a half and three quarters of a period later
   (:func:`shift_phase`, translated to pass through alpha0), are solved from, in rounds while a
   round improves the best. On the high-Re energy problem this lifted 101.3 to 103.0. Other
   copies were measured and dropped: omega moved by +-1 or +-2 ripple periods ended below the
   optimum they came from in 11 of 12 cases; the mirrored loop (alpha -> -alpha) and the
   time-reversed loop with the joints swapped ended exactly at the optimum they came from.
5. **Continuation in omega** from the ``CONTINUE`` best optima of each round not yet copied
   (:func:`continued`): the optimum's shape solved with its frequency held at 0.9, 0.95, 1.05 and
   1.1 times its own, then freed from where that ended. Holding omega lets the loop's shape follow
   the moving optimum across the ripple instead of falling back into the basin it came from. It is
   what settled the two energy problems, which have several near-equal optima (the same loop
   carried by the second or the third harmonic, at frequencies one ripple apart): with 32 starts,
   seeds 0, 1, 2 of the search without it ended at 102.93, 104.19, 103.72 on the high-Re energy
   problem; with it (six factors, 0.85-1.15), continuing the best optimum only, at 104.39, 104.19,
   104.39, and continuing the best two (``CONTINUE = 2``), 104.39 from all three; on the low-Re
   energy problem seeds 1 and 4 ended at 182.47 without it and at 183.03, the best any seed found,
   with it (16 starts). Two cheaper ideas were measured and dropped: random perturbations of the
   best optimum's coefficients (standard deviation 0.1 and 0.3 rad, 12 each, scanned) all fell back
   into it, and moving the loop's dominant harmonic to another harmonic (the frequency divided
   accordingly, the same loop in a larger space) ended below the optimum it came from. The factors
   0.85 and 1.15 were tried too and dropped: in the convergence study's 40 searches (four problems,
   five seeds, 16 and 32 starts) neither ever gave the best, and without them the default search
   fits its time budget.

**Symmetries under the fixed initial shape.** The mirror image alpha -> -alpha is an exact
symmetry of the dynamics (checked by rollout: the same world x, y and theta negated), and
running a loop backwards reverses the net displacement of its periodic part. But the mirror maps
alpha0 = (0.6, 0.32) to -alpha0, and time reversal swaps the episode's start and end, so with
alpha(0) = alpha0 and theta(0) = 0 fixed neither maps the problem to itself (nor does swapping
the joints: with this model's body frame it changes the motion, checked by rollout). They can
only make further starts, whose loops are translated to pass through alpha0, and as such they
were measured above.

The default number of starts (``STARTS``) and what the search reaches are measured by
``benchmarks/bench_optim_convergence.py`` (best against starts and seeds,
``benchmarks/results/optim_convergence.json``; the README quotes it). The best replayed return
over every solve and every start itself is kept, so the result is never below a warm start or a
start.
"""

from __future__ import annotations

import math
import multiprocessing
import time

import casadi as ca
import numpy as np

from swimbench.checks import is_int
from swimbench.gaits import FourierGait, GaitPolicy
from swimbench.io import versions
from swimbench.optim.problem import (IPOPT_OPTIONS, OptimisationError, Problem, Transcription,
                                     solve_ipopt)

#: Slowest frequency: a quarter of a period per episode of 40 s.
OMEGA_MIN = 2 * math.pi / 160.0
#: Starts whose return is within this relative distance of the best count as reaching it.
REACHED_TOL = 1e-5
#: IPOPT's iteration limit per start. A start still crawling after this many iterations is
#: abandoned (reported unsolved): measured here, winning starts needed 40-130 iterations, and the
#: few that ran past 200 (up to 320) all ended in poor local optima, at a third of the run time.
MAX_ITER = 200
#: Generated starts of the default search: the convergence study's smallest count at which five
#: seeds agree and doubling the starts moves no best by more than 0.2 % (see the README), on three
#: problems; on the low-Re energy problem 128 starts found a better optimum that no smaller count did.
STARTS = 16
#: Phase shifts of each start tried by the coarse scan (:class:`Scanner`), rad. Only the start's
#: own phase: scanning eight phases too cost ten times as much and found no better optima.
SCAN_PHASES = (0.0,)
#: Fractions of the speed limit the fastest joint reaches, tried by the coarse scan.
SCAN_SPEEDS = tuple(round(0.3 + 0.025 * j, 4) for j in range(29))
#: The best distinct optima whose phase-shifted copies are solved from, and the shifts, rad.
REFINE = 3
REFINE_PHASES = (math.pi / 2, math.pi, 3 * math.pi / 2)
#: At most this many rounds of copies (a round runs only if the one before improved the best).
REFINE_ROUNDS = 3
#: Continuation in omega from the best optima of each round not yet copied: solved first with the
#: frequency held at these multiples of their own, then free (:func:`continued`).
CONTINUE = 2
CONTINUE_FACTORS = (0.9, 0.95, 1.05, 1.1)


def omega_max(harmonics: int, dt: float) -> float:
    """Fastest frequency: four samples per period of the highest harmonic, rad/s."""
    return math.pi / (2 * harmonics * dt)


class FourierParameters:
    """The map w = (a, b, omega) -> gait and shape samples, for N harmonics (w as documented in the
    module docstring; a and b are stored row by row, joint 1 first)."""

    def __init__(self, problem: Problem, harmonics: int):
        self.problem = problem
        self.harmonics = harmonics
        self.n = 4 * harmonics + 1
        w = ca.MX.sym("w", self.n)
        self.samples_fn = ca.Function("samples", [w], [self.samples(w)])

    def samples(self, w):
        """alpha(t_0) .. alpha(t_T), 2 x (T + 1), as a CasADi expression of w (SX or MX; MX
        keeps it to a few matrix operations, which its AD differentiates cheaply)."""
        s, N = self.problem.settings, self.harmonics
        a = ca.reshape(w[:2 * N], N, 2).T
        b = ca.reshape(w[2 * N:4 * N], N, 2).T
        c0 = ca.DM(s.alpha0) - ca.sum2(a)
        phase = w[-1] * ca.DM(np.outer(np.arange(1, N + 1), np.arange(s.steps + 1) * s.dt))
        return ca.repmat(c0, 1, s.steps + 1) + a @ ca.cos(phase) + b @ ca.sin(phase)

    def bounds(self):
        s = self.problem.settings
        lb = np.r_[np.full(4 * self.harmonics, -np.inf), OMEGA_MIN]
        ub = np.r_[np.full(4 * self.harmonics, np.inf), omega_max(self.harmonics, s.dt)]
        return lb, ub

    def to_gait(self, w, name: str = "gait") -> FourierGait:
        w = np.asarray(w, dtype=float).ravel()
        N = self.harmonics
        a = w[:2 * N].reshape(2, N)
        b = w[2 * N:4 * N].reshape(2, N)
        return FourierGait(c0=np.asarray(self.problem.settings.alpha0) - a.sum(axis=1), a=a, b=b,
                           omega=w[-1], name=name)

    def from_gait(self, gait: FourierGait) -> np.ndarray:
        """w of a gait with at most N harmonics (zero-padded). Its offsets are recomputed from
        alpha(0) = alpha0, so a gait that does not start at alpha0 is shifted to do so."""
        N = self.harmonics
        if gait.harmonics > N:
            raise ValueError(f"a gait with {gait.harmonics} harmonics cannot seed N = {N}")
        a, b = np.zeros((2, N)), np.zeros((2, N))
        a[:, :gait.harmonics], b[:, :gait.harmonics] = gait.a, gait.b
        return np.r_[a.ravel(), b.ravel(), gait.omega]

    def shapes(self, w) -> np.ndarray:
        """alpha(t_k), (T + 1, 2)."""
        return np.asarray(self.samples_fn(w)).T


class ReducedNLP:
    """Variables w only; every shape sample and secant velocity is a constraint row; L-BFGS."""

    name = "reduced, L-BFGS"

    def __init__(self, params: FourierParameters, ipopt: dict | None = None):
        self.params = params
        problem, s = params.problem, params.problem.settings
        w = ca.MX.sym("w", params.n)
        alpha = params.samples_fn(w)
        ret, _, _ = problem.episode_return_expr(alpha)
        velocity = (alpha[:, 1:] - alpha[:, :-1]) / s.dt
        g = ca.vertcat(ca.vec(alpha[:, 1:]), ca.vec(velocity))
        opts = {"print_time": False, "ipopt": {**IPOPT_OPTIONS, "max_iter": 5 * MAX_ITER,
                                               "hessian_approximation": "limited-memory",
                                               **(ipopt or {})}}
        self.solver = ca.nlpsol("fourier", "ipopt", {"x": w, "f": -ret, "g": g}, opts)
        T = s.steps
        self.lbg = np.r_[np.full(2 * T, -s.alpha_bound), np.full(2 * T, -s.v_bound)]
        self.lbx, self.ubx = params.bounds()

    def solve(self, w0, omega=None):
        """(w, stats) from the start w0 (see :func:`swimbench.optim.problem.solve_ipopt`); with
        ``omega``, first with the frequency held there (:func:`continued`)."""
        def once(w_start, lbx, ubx):
            return solve_ipopt(self.solver, x0=w_start, lbx=lbx, ubx=ubx, lbg=self.lbg,
                               ubg=-self.lbg)
        return continued(once, w0, self.lbx, self.ubx, omega)


class LiftedNLP:
    """The multiple-shooting transcription plus the rows A = F(w); exact sparse Hessian."""

    name = "lifted, exact Hessian"

    def __init__(self, params: FourierParameters, ipopt: dict | None = None):
        self.params = params
        w = ca.MX.sym("w", params.n)
        shapes = ca.vec(params.samples(w)[:, 1:])                         # alpha_1 .. alpha_T
        self.transcription = tr = Transcription(params.problem, shapes=(w, shapes))
        opts = {"print_time": False, **tr.derivatives,
                "ipopt": {**IPOPT_OPTIONS, "max_iter": MAX_ITER, **(ipopt or {})}}
        self.solver = ca.nlpsol("fourier", "ipopt", tr.nlp, opts)
        wl, wu = params.bounds()
        self.lbx, self.ubx = tr.bounds(wl, wu)

    def solve(self, w0, omega=None):
        """(w, stats) from the start w0; with ``omega``, first with the frequency held there
        (:func:`continued`)."""
        tr, params = self.transcription, self.params
        s = params.problem.settings

        def once(w_start, lbx, ubx):
            actions = np.diff(params.shapes(w_start), axis=0) / s.dt
            x, stats = solve_ipopt(self.solver, x0=np.r_[tr.initial(actions), w_start], lbx=lbx,
                                   ubx=ubx, lbg=0, ubg=0)
            return x[tr.n_core:], stats
        return continued(once, w0, self.lbx, self.ubx, omega)


def continued(once, w0, lbx, ubx, omega=None):
    """One solve ``once(w_start, lbx, ubx) -> (w, stats)`` from w0 or, with ``omega``, two: the
    first with the frequency (the last variable) held at ``omega`` and the start's shape, the
    second free from where the first ended (continuation in omega). Two-stage stats add the
    iterations and times and keep the last status; a failed first stage is the result."""
    if omega is None:
        return once(w0, lbx, ubx)
    lb_held, ub_held = np.array(lbx, dtype=float), np.array(ubx, dtype=float)
    lb_held[-1] = ub_held[-1] = omega
    w1, held = once(np.r_[np.asarray(w0, dtype=float)[:-1], omega], lb_held, ub_held)
    if not held["success"]:
        return w1, held
    w, stats = once(w1, lbx, ubx)
    return w, {**stats, "iterations": held["iterations"] + stats["iterations"],
               "wall_time_s": held["wall_time_s"] + stats["wall_time_s"]}


FORMULATIONS = {"reduced": ReducedNLP, "lifted": LiftedNLP}


# -- initial guesses -----------------------------------------------------------------------------

def _fit(params: FourierParameters, a, b, speed: float) -> np.ndarray:
    """w of a loop given by unit-frequency coefficients (a, b) (2 x N) centred on 0: shifted in
    phase to start at its point nearest alpha0 (the offsets c0 then take up the small
    difference), shrunk about alpha0 until it stays within 90 % of the joint limit, and timed so
    that its fastest joint moves at ``speed`` times the speed limit."""
    s = params.problem.settings
    k = np.arange(1, params.harmonics + 1)
    alpha0 = np.asarray(s.alpha0)
    phase = np.linspace(0, 2 * np.pi, 1440, endpoint=False)
    cos, sin = np.cos(np.outer(phase, k)), np.sin(np.outer(phase, k))
    x0 = phase[np.argmin(np.sum((cos @ a.T + sin @ b.T - alpha0) ** 2, axis=1))]
    # loop(x + x0): a_k cos k(x + x0) + b_k sin k(x + x0)
    a, b = a * np.cos(k * x0) + b * np.sin(k * x0), b * np.cos(k * x0) - a * np.sin(k * x0)
    move = cos @ a.T + sin @ b.T - a.sum(axis=1)            # alpha(phase) - alpha0, (phases, 2)
    # the largest r <= 1 with |alpha0 + r move| <= 0.9 alpha_max everywhere (linear in r)
    limit = 0.9 * s.alpha_max
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(move > 0, (limit - alpha0) / move, (limit + alpha0) / -move)
    room[move == 0] = np.inf
    shrink = min(1.0, float(np.min(room)))
    a, b = shrink * a, shrink * b
    rate = np.max(np.abs(sin @ (-k * a).T + cos @ (k * b).T))             # max |d alpha / d phase|
    lo, hi = params.bounds()
    omega = float(np.clip(speed * s.v_max / max(rate, 1e-12), lo[-1], hi[-1]))
    return np.r_[a.ravel(), b.ravel(), omega]


def _spread(options: list[tuple]) -> list[tuple]:
    """Reorder so that each next option differs from the ones before it in as many attributes as
    possible (greedy; ties keep the original order): the first few starts already vary in all."""
    chosen, rest = [options[0]], list(options[1:])
    while rest:
        best = max(rest, key=lambda o: min(sum(x != y for x, y in zip(o, c)) for c in chosen))
        chosen.append(best)
        rest.remove(best)
    return chosen


def _structured_options(harmonics: int) -> list[tuple]:
    """(amplitude, lag, ratio, square) of the structured starts, spread (see
    :func:`initial_guesses`)."""
    options = []
    for amp in (0.9, 0.6):
        for lag in (math.pi / 2, math.pi / 3, 2 * math.pi / 3):
            for ratio in (1.0, 0.7):
                for square in ((False, True) if harmonics >= 3 else (False,)):
                    options.append((amp, lag, ratio, square))
    return _spread(options)


def initial_guesses(params: FourierParameters, count: int,
                    seed: int) -> list[tuple[str, np.ndarray]]:
    """The first ``count`` of a sequence of labelled starting points w, deterministic in ``seed``.

    The sequence alternates structured and random starts (structured first) until the structured
    ones run out (12 of them, 24 for N >= 3), then continues with random ones, so the starts of a
    smaller ``count`` are the first starts of a larger one. Structured: BFG-like loops centred on
    0, alpha_1 = A cos(x), alpha_2 = A cos(x + lag) with joint 2 leading by a lag in (pi/2, pi/3,
    2 pi/3), amplitudes 0.9 and 0.6 of the limit, the second joint's amplitude equal or 0.7 of the
    first and, for N >= 3, squarer loops (a third harmonic of -1/6). Random: coefficients with
    standard deviation 0.5 / k for harmonic k. Each is started at its point nearest alpha0,
    fitted into the box and timed (:func:`_fit`): near the speed limit (90 %, or 60 % in
    alternate structured ones, which the energy task may prefer; a random 70-95 % for the random
    ones).
    """
    N = params.harmonics
    amax = params.problem.settings.alpha_max
    structured = _structured_options(N)
    rng = np.random.default_rng(seed)
    scale = 0.5 * amax / np.arange(1, N + 1)
    guesses, n_struct, n_random = [], 0, 0
    for j in range(count):
        if j % 2 == 0 and n_struct < len(structured):
            amp, lag, ratio, square = structured[n_struct]
            a, b = np.zeros((2, N)), np.zeros((2, N))
            for i, (A, phi) in enumerate(((amp * amax, 0.0), (ratio * amp * amax, lag))):
                # A cos(x + phi) = A cos(phi) cos(x) - A sin(phi) sin(x), and -A/6 cos 3(x + phi)
                a[i, 0], b[i, 0] = A * math.cos(phi), -A * math.sin(phi)
                if square:
                    a[i, 2], b[i, 2] = -A / 6 * math.cos(3 * phi), A / 6 * math.sin(3 * phi)
            label = f"loop A={amp:g} lag={lag:.2f} ratio={ratio:g}" + (" square" if square else "")
            guesses.append((label, _fit(params, a, b, 0.9 if n_struct % 2 == 0 else 0.6)))
            n_struct += 1
        else:
            a, b = rng.normal(size=(2, N)) * scale, rng.normal(size=(2, N)) * scale
            guesses.append((f"random {n_random}", _fit(params, a, b, rng.uniform(0.7, 0.95))))
            n_random += 1
    return guesses


def shift_phase(params: FourierParameters, w, phase: float) -> np.ndarray:
    """w of the same loop entered at another point: alpha(t) = alpha0 - L(phase) + L(omega t +
    phase), with L the loop's oscillating part. The loop is translated so that it still passes
    through alpha0 at t = 0."""
    N = params.harmonics
    w = np.asarray(w, dtype=float)
    a, b = w[:2 * N].reshape(2, N), w[2 * N:4 * N].reshape(2, N)
    k = np.arange(1, N + 1)
    a2 = a * np.cos(k * phase) + b * np.sin(k * phase)
    b2 = b * np.cos(k * phase) - a * np.sin(k * phase)
    return np.r_[a2.ravel(), b2.ravel(), w[-1]]


class Scanner:
    """The coarse grid search that times each start before IPOPT sees it.

    For a start w it evaluates the exact objective (the reduced form, one batched evaluation of
    the episode per grid point) on a grid: every phase shift of ``SCAN_PHASES``
    (:func:`shift_phase`) times every frequency omega = f v_max / r for f in ``SCAN_SPEEDS``, r
    the loop's largest d alpha / d phase (so f is the fraction of the speed limit the fastest
    joint reaches), plus w itself; it keeps the best point that stays within the limits. The return ripples in omega
    (the episode cuts the last period at a phase set by omega) with a period of about
    2 pi / 40 s = 0.16 rad/s; the grid is finer than that, so each start begins on the best
    ripple the coarse grid sees rather than on the one its frequency happened to fall into.
    """

    def __init__(self, params: FourierParameters):
        self.params = params
        s = params.problem.settings
        w = ca.MX.sym("w", params.n)
        alpha = params.samples_fn(w)
        value, _, _ = params.problem.episode_return_expr(alpha)
        velocity = (alpha[:, 1:] - alpha[:, :-1]) / s.dt
        f = ca.Function("scan", [w], [value, ca.mmax(ca.fabs(alpha[:, 1:])),
                                      ca.mmax(ca.fabs(velocity))])
        self.grid = len(SCAN_PHASES) * len(SCAN_SPEEDS) + 1
        self.batch = f.map(self.grid)
        self.lo, self.hi = params.bounds()

    def evaluate(self, ws: np.ndarray) -> np.ndarray:
        """Returns of gaits w (columns of ``ws``, n x grid); -inf where a limit is exceeded."""
        s = self.params.problem.settings
        value, amax, vmax = (np.asarray(v).ravel() for v in self.batch(ws))
        ok = (amax <= s.alpha_bound) & (vmax <= s.v_bound)
        return np.where(ok, value, -np.inf)

    def scan(self, w) -> tuple[np.ndarray, dict]:
        """The best grid point for start w, and {return_before, return, phase, speed}."""
        params, N = self.params, self.params.harmonics
        s = params.problem.settings
        w = np.asarray(w, dtype=float)
        k = np.arange(1, N + 1)
        x = np.linspace(0, 2 * np.pi, 360, endpoint=False)
        points, labels = [w], [(0.0, None)]
        for phase in SCAN_PHASES:
            shifted = shift_phase(params, w, phase)
            a, b = shifted[:2 * N].reshape(2, N), shifted[2 * N:4 * N].reshape(2, N)
            rate = np.max(np.abs(np.sin(np.outer(x, k)) @ (-k * a).T
                                 + np.cos(np.outer(x, k)) @ (k * b).T))
            for speed in SCAN_SPEEDS:
                omega = float(np.clip(speed * s.v_max / max(rate, 1e-12), self.lo[-1],
                                      self.hi[-1]))
                points.append(np.r_[shifted[:-1], omega])
                labels.append((phase, speed))
        values = self.evaluate(np.column_stack(points))
        best = int(np.argmax(values))
        phase, speed = labels[best]
        return points[best], {"return_before": float(values[0]), "return": float(values[best]),
                              "phase": phase, "speed": speed}


# -- the multi-start optimisation ----------------------------------------------------------------

def replay(problem: Problem, gait: FourierGait) -> dict:
    """The gait replayed in the protocol: return, distance, penalty, clip, shapes and actions."""
    s = problem.settings
    actions = GaitPolicy(gait, s.dt).actions(s.steps)
    run = problem.evaluate(actions)
    return {**run, "actions": actions, "alpha": gait(np.arange(s.steps + 1) * s.dt)}


_WORKER_NLP = None  # the NLP a forked worker inherits from its parent (see _solve_all)


def _solve_in_worker(task):
    return _WORKER_NLP.solve(*task)


def _solve_all(nlp, starts: list, jobs: int):
    """Solve from every start (a pair (w0, omega held first or None)), in order; with ``jobs`` > 1
    in that many forked processes, which inherit the built NLP (each start is independent and
    deterministic, so the results are the same as in one process)."""
    global _WORKER_NLP
    if jobs <= 1 or len(starts) <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        yield from (nlp.solve(*task) for task in starts)
        return
    _WORKER_NLP = nlp
    try:
        with multiprocessing.get_context("fork").Pool(min(jobs, len(starts))) as pool:
            yield from pool.imap(_solve_in_worker, starts, chunksize=1)
    finally:
        _WORKER_NLP = None


def within_limits(params: FourierParameters, w) -> tuple[np.ndarray, float]:
    """w with its loop shrunk about alpha0 just enough that every sample and secant velocity is
    within the bounds (``MARGIN`` inside the limits), and the factor r <= 1 applied.

    IPOPT meets the rows alpha_k = F_k(w) to its tolerance (about 1e-9 rad), so the gait of a
    solution whose shapes sit on a bound can overshoot the limit by that much, and the
    environment's clip would then act. alpha(t) - alpha0 and the velocities are linear in
    (a, b), so scaling both by r scales the excursion; r is 1 - O(1e-9) when it acts at all.
    """
    s = params.problem.settings
    w = np.asarray(w, dtype=float)
    alpha = params.shapes(w)
    excursion = alpha[1:] - np.asarray(s.alpha0)
    velocity = np.diff(alpha, axis=0) / s.dt
    if np.all(np.abs(alpha[1:]) <= s.alpha_bound) and np.all(np.abs(velocity) <= s.v_bound):
        return w, 1.0
    alpha0 = np.broadcast_to(np.asarray(s.alpha0), excursion.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(excursion > 0, (s.alpha_bound - alpha0) / excursion,
                        (s.alpha_bound + alpha0) / -excursion)
        speed_room = s.v_bound / np.abs(velocity)
    r = min(1.0, float(np.nanmin(room[excursion != 0], initial=np.inf)),
            float(np.nanmin(speed_room[velocity != 0], initial=np.inf))) * (1 - 1e-12)
    N = params.harmonics
    return np.r_[r * w[:4 * N], w[-1]], r


class _Search:
    """The bookkeeping of one search: solves (memoised), their records, and the candidates."""

    def __init__(self, problem, params, nlp, jobs, log, memo, key):
        self.problem, self.params, self.nlp, self.jobs, self.log = problem, params, nlp, jobs, log
        self.memo, self.key = ({} if memo is None else memo), key
        self.records, self.candidates = [], []

    def solve(self, entries: list[dict]) -> None:
        """Solve from each entry's ``w0`` (a dict with ``label``, ``stage`` and, for a
        continuation, the ``omega`` held in its first stage), in order."""
        keys = [(self.key, e["w0"].tobytes(), e.get("omega")) for e in entries]
        todo = [i for i, k in enumerate(keys) if k not in self.memo]
        tasks = [(entries[i]["w0"], entries[i].get("omega")) for i in todo]
        for i, solution in zip(todo, _solve_all(self.nlp, tasks, self.jobs)):
            self.memo[keys[i]] = solution
        for entry, k in zip(entries, keys):
            w, stats = self.memo[k]
            record = {"label": entry["label"], "stage": entry["stage"], **stats, "return": None}
            if "scan" in entry:
                record["scan"] = entry["scan"]
            if stats["success"]:
                w, shrink = within_limits(self.params, w)
                if shrink < 1.0:
                    record["shrunk_by"] = 1.0 - shrink
                gait = self.params.to_gait(w)
                score = replay(self.problem, gait)
                record.update(**{k: score[k] for k in ("return", "distance_m", "penalty",
                                                       "clipped")}, gait=gait.to_dict())
                if score["clipped"] == 0.0:
                    self.candidates.append((score["return"], gait, score, record))
                else:  # cannot happen within MARGIN; never report a gait the clips would change
                    record.update(success=False, status="limits violated in replay")
            self.records.append(record)
            if self.log is not None:
                self.log(f"  {record['label']:44s} {record['status']:26s} "
                         f"{record['iterations']:4d} it {record['wall_time_s']:6.2f} s  return "
                         + ("-" if record["return"] is None else f"{record['return']:.4f}"))

    def keep(self, label: str, w, status: str = "start kept") -> None:
        """Add the gait of w itself (unsolved) as a candidate, if it replays within the limits:
        the result is then never below it."""
        gait = self.params.to_gait(w)
        score = replay(self.problem, gait)
        if score["clipped"] == 0.0:
            self.candidates.append((score["return"], gait, score,
                                    {"label": label, "status": status, "iterations": 0}))

    def best(self) -> float:
        return max((c[0] for c in self.candidates), default=-math.inf)

    def distinct_optima(self, count: int) -> list[tuple[float, np.ndarray]]:
        """The ``count`` best solved optima, each more than ``REACHED_TOL`` from the others."""
        solved = sorted(((r["return"], self.params.from_gait(FourierGait.from_dict(r["gait"])))
                         for r in self.records if r["success"]), key=lambda c: -c[0])
        chosen = []
        for value, w in solved:
            if all(abs(value - v) > REACHED_TOL * abs(v) for v, _ in chosen):
                chosen.append((value, w))
            if len(chosen) == count:
                break
        return chosen


def optimise(problem: Problem, harmonics: int, *, starts: int = STARTS, seed: int = 0,
             warm_start=None, formulation: str = "lifted", ipopt: dict | None = None,
             jobs: int = 1, log=None, scan: bool = True, refine: int = REFINE,
             memo: dict | None = None) -> dict:
    """The Fourier-N optimum of one problem: the global search of the module docstring.

    :param problem: the :class:`swimbench.optim.problem.Problem`.
    :param harmonics: N >= 1.
    :param starts: number of generated starts (>= 1); see :func:`initial_guesses`. The default,
        ``STARTS``, is where the convergence study found the best no longer moving.
    :param seed: seed of the random starts.
    :param warm_start: a :class:`FourierGait` or a list of them with at most N harmonics (e.g. the
        N - 1 optimum), each solved from as given and, scanned, as a further start. The result is
        never worse than the best warm start nor than any start: if every solve ends below one,
        that gait (zero-padded) is kept.
    :param formulation: ``"lifted"`` (exact Hessian, the default) or ``"reduced"`` (L-BFGS).
    :param ipopt: extra IPOPT options (e.g. ``{"max_iter": 5}``).
    :param jobs: processes to solve the starts in (forked; 1: in this process).
    :param log: optional callable taking one line of progress per start.
    :param scan: time each start on the coarse grid of :class:`Scanner` first (``False``: solve
        the starts as generated, the search before the convergence study).
    :param refine: phase-shifted copies of this many of the best distinct optima (at most
        ``starts``) are solved from, in rounds while they improve the best (0: none).
    :param memo: a dict that keeps every solve, keyed by the problem, N, the options and the
        start; a later call with the same dict reuses them (the convergence study's nested
        start counts). The result is the same with or without it.
    :return: the result record (the keys of ``fourier-*.json``, see :mod:`swimbench.optim`).
    :raises OptimisationError: if IPOPT fails on every start.
    """
    for name, value, least in (("harmonics", harmonics, 1), ("starts", starts, 1),
                               ("refine", refine, 0)):
        if not is_int(value) or value < least:
            raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
    harmonics, starts, refine = int(harmonics), int(starts), int(refine)
    began = time.perf_counter()
    params = FourierParameters(problem, harmonics)
    build = time.perf_counter()
    nlp = FORMULATIONS[formulation](params, ipopt)
    scanner = Scanner(params) if scan else None
    build = time.perf_counter() - build
    warm = [] if warm_start is None else (
        [warm_start] if isinstance(warm_start, FourierGait) else list(warm_start))
    key = (problem.swimmer_name, problem.task, repr(problem.settings),
           harmonics, formulation, repr(sorted((ipopt or {}).items())))
    search = _Search(problem, params, nlp, jobs, log, memo, key)

    entries = []
    for g in warm:
        w0 = params.from_gait(g)
        label = f"warm start {g.name} (h{g.harmonics})"
        entries.append({"label": label, "stage": "warm", "w0": w0})
        search.keep(f"{label} kept", w0, "warm start kept")
        if scanner is not None:
            w1, info = scanner.scan(w0)
            entries.append({"label": f"{label} scanned", "stage": "warm", "w0": w1, "scan": info})
    for label, w0 in initial_guesses(params, starts, seed):
        entry = {"label": label, "stage": "start", "w0": w0}
        if scanner is not None:
            entry["w0"], entry["scan"] = scanner.scan(w0)
        entries.append(entry)
    search.solve(entries)
    for entry in entries:
        if entry["stage"] == "start" and "scan" in entry and \
                entry["scan"]["return"] > search.best():
            search.keep(f"{entry['label']} (scanned, unsolved) kept", entry["w0"])

    copied, refine = set(), min(refine, starts)  # one start has one optimum to copy
    lo, hi = params.bounds()
    for _ in range(REFINE_ROUNDS if refine else 0):
        before = search.best()
        fresh = [(v, w) for v, w in search.distinct_optima(refine) if round(v, 6) not in copied]
        copies = []
        for rank, (value, w) in enumerate(fresh):
            copied.add(round(value, 6))
            copies += [{"label": f"copy of {value:.4f}, phase {phase:.2f}", "stage": "copy",
                        "w0": shift_phase(params, w, phase)} for phase in REFINE_PHASES]
            if rank < CONTINUE:
                copies += [{"label": f"copy of {value:.4f}, omega x {factor:g} first",
                            "stage": "continuation", "w0": w,
                            "omega": float(np.clip(factor * w[-1], lo[-1], hi[-1]))}
                           for factor in CONTINUE_FACTORS]
        if not copies:
            break
        search.solve(copies)
        if search.best() <= before * (1 + REACHED_TOL):
            break

    records = search.records
    if not any(r["success"] for r in records):
        statuses = sorted({r["status"] for r in records})
        raise OptimisationError(f"IPOPT failed on every start of {problem.swimmer_name} "
                                f"{problem.task} h{harmonics} ({', '.join(statuses)})")
    best_return, gait, score, best = max(search.candidates, key=lambda c: c[0])
    solved = [r["return"] for r in records if r["success"]]
    gait = FourierGait(gait.c0, gait.a, gait.b, gait.omega,
                       name=f"optimal-{harmonics}-{problem.swimmer_name}-{problem.task}")
    objective = reduced_return(problem, params, params.from_gait(gait))
    return {
        "kind": "fourier", "swimmer": problem.swimmer_name, "task": problem.task,
        "harmonics": harmonics, "gait": gait.to_dict(),
        "return": best_return, "distance_m": score["distance_m"], "penalty": score["penalty"],
        "objective": objective, "replay_error": abs(objective - best_return) / abs(best_return),
        "bfg_return": problem.bfg_return, "ratio_to_bfg": best_return / problem.bfg_return,
        "active_constraints": problem.active_constraints(score["alpha"], score["actions"]),
        "ipopt": {"status": best["status"], "iterations": best["iterations"],
                  "wall_time_s": sum(r["wall_time_s"] for r in records), "build_time_s": build,
                  "elapsed_s": time.perf_counter() - began, "jobs": jobs,
                  "formulation": nlp.name},
        "starts": {"count": len(records), "generated": starts, "warm": len(warm),
                   "copies": sum(r["stage"] == "copy" for r in records),
                   "continuations": sum(r["stage"] == "continuation" for r in records),
                   "solved": len(solved),
                   "reached_best": int(sum(r >= best_return - REACHED_TOL * abs(best_return)
                                           for r in solved)),
                   "spread": (max(solved) - min(solved)) / abs(best_return),
                   "returns": [r["return"] for r in records], "details": records,
                   "seed": seed, "best_label": best["label"],
                   "search": {"scan": scan, "refine": refine, "scan_phases": len(SCAN_PHASES),
                              "scan_speeds": list(SCAN_SPEEDS),
                              "continue_factors": list(CONTINUE_FACTORS) if refine else [],
                              "converged_starts": STARTS}},
        "settings": problem.settings.to_dict(), "versions": versions(),
    }


def reduced_return(problem: Problem, params: FourierParameters, w) -> float:
    """The optimiser's objective function (as a return; the reduced form) at w. It equals IPOPT's
    lifted objective wherever the Fourier rows hold, and the replayed return within rounding."""
    w_mx = ca.MX.sym("w", params.n)
    ret, _, _ = problem.episode_return_expr(params.samples_fn(w_mx))
    return float(ca.Function("objective", [w_mx], [ret])(w))


def sweep(problem: Problem, harmonics, **kwargs) -> list[dict]:
    """Fourier optima for each N in ``harmonics`` (increasing), each warm-started from the one
    before (zero-padded), so the return never decreases with N. Keyword arguments as
    :func:`optimise`; a ``warm_start`` seeds the first N only."""
    results, warm = [], kwargs.pop("warm_start", None)
    for n in sorted(set(harmonics)):
        result = optimise(problem, n, warm_start=warm, **kwargs)
        results.append(result)
        warm = FourierGait.from_dict(result["gait"])
    return results

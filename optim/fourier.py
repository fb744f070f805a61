"""Fourier-N optimal gaits: one IPOPT NLP over the coefficients and the frequency, many starts.

The gait (:class:`swimbench.gaits.FourierGait`) is

    alpha_i(t) = c_i0 + sum_{k=1..N} (a_ik cos(k omega t) + b_ik sin(k omega t)),

and the decision variables are w = (a, b, omega), 4N + 1 numbers (2 n N + 1 for a swimmer of n
joints); the offsets follow from
alpha(0) = alpha0, c_i0 = alpha0_i - sum_k a_ik, so that equality holds exactly rather than to
IPOPT's tolerance. The objective is the environment's episode return of the gait played by
:class:`swimbench.gaits.GaitPolicy` (secant velocities a_k = (alpha(t_{k+1}) - alpha(t_k)) / dt),
computed as in :mod:`swimbench.optim.problem`. Constraints at every step k:
|alpha(t_k)| <= alpha_max (k = 1 .. T) and |a_k| <= v_max (k = 0 .. T-1), ``MARGIN`` inside.
omega is bounded to [OMEGA_MIN, pi / (2 N dt)]: at least a quarter of a period per episode, and
at least four samples per period of the highest harmonic. (The NLP actually solved is the lifted
form below, whose variables include the 2000 shapes and actions; the Fourier rows tie them to w,
and the limits become simple bounds on them.)

The search (:func:`optimise`): structured and random starts, each timed by a coarse scan in
omega and solved; copies of the best optima entered a quarter, a half and three quarters of a
period later; sweeps in omega from the best (each held solve started from the one before, the
maxima of each held path freed); all on a coarser time grid (:func:`coarse_factor`), the best
polished on the true one. The return ripples in omega and the loop's shape has many basins, so
each part is there because a measurement showed the optimum missed without it:
``docs/optimisation.md`` says which, with the numbers and the searches tried and dropped.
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
                                     coarsened, count_reached, exact_coarsenings, links_tag,
                                     solve_ipopt)

#: Slowest frequency: a quarter of a period per episode of 40 s.
OMEGA_MIN = 2 * math.pi / 160.0
#: Starts whose return is within this relative distance of the best count as reaching it.
REACHED_TOL = 1e-5
#: IPOPT's iteration limit per start. A start still crawling after this many iterations is
#: abandoned (reported unsolved): measured here, winning starts needed 40-130 iterations, and the
#: few that ran past 200 (up to 320) all ended in poor local optima, at a third of the run time.
MAX_ITER = 200
#: Generated starts of the default search: the count at which the convergence study (see the
#: README) has the seeds agree and doubling the starts move no best by more than 0.2 %.
STARTS = 32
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
#: Continuation in omega (:func:`swept`): from the ``CONTINUE`` best optima of each round not yet
#: copied, the frequency is held at omega* (1 + j SWEEP_STEP) and omega* (1 - j SWEEP_STEP),
#: j = 1 .. SWEEP_STEPS (about ten steps per ripple of the return, to +-20 %), each held solve
#: started from the one before; the local maxima along each path are then freed (polished).
CONTINUE = 2
SWEEP_STEP = 0.0125
SWEEP_STEPS = 16
#: Multi-resolution (:func:`coarse_factor`): the search runs on a time grid this many times
#: coarser (same episode, R times the step), and its best ``FINE_POLISH`` distinct optima are
#: polished on the true grid. 1: the whole search on the true grid.
COARSE = 4
FINE_POLISH = 6
#: The coarse grid keeps harmonics x R at most this (for the top harmonic near the speed limit,
#: about 6 samples per period): R = 4 for N <= 3, 2 for N = 4 to 6.
COARSE_HARMONIC_STEPS = 12
#: IPOPT's first barrier parameter for the polishes, which start from a converged held solution:
#: with IPOPT's default (0.1) the first iterations push the shapes off the joint limits they sit
#: on, and the solve can leave the basin it started in.
WARM_MU = 1e-5


def coarse_factor(steps: int, harmonics: int, coarse: int = COARSE) -> int:
    """The coarsening R of the search grid: the largest R <= ``coarse`` that divides the episode's
    ``steps`` with R x harmonics <= ``COARSE_HARMONIC_STEPS`` (1: none)."""
    return max(r for r in exact_coarsenings(steps, coarse)
               if r == 1 or r * harmonics <= COARSE_HARMONIC_STEPS)


def omega_max(harmonics: int, dt: float) -> float:
    """Fastest frequency: four samples per period of the highest harmonic, rad/s."""
    return math.pi / (2 * harmonics * dt)


class FourierParameters:
    """The map w = (a, b, omega) -> gait and shape samples, for N harmonics (w as documented in the
    module docstring; a and b are stored row by row, joint 1 first)."""

    def __init__(self, problem: Problem, harmonics: int):
        self.problem = problem
        self.harmonics = harmonics
        self.n_joints = problem.n_joints
        self.n_coefficients = 2 * self.n_joints * harmonics      # a and b: 4N for three links
        self.n = self.n_coefficients + 1
        w = ca.MX.sym("w", self.n)
        self.samples_fn = ca.Function("samples", [w], [self.samples(w)])

    def samples(self, w):
        """alpha(t_0) .. alpha(t_T), n_joints x (T + 1), as a CasADi expression of w (SX or MX;
        MX keeps it to a few matrix operations, which its AD differentiates cheaply)."""
        s, N, nj = self.problem.settings, self.harmonics, self.n_joints
        a = ca.reshape(w[:nj * N], N, nj).T
        b = ca.reshape(w[nj * N:2 * nj * N], N, nj).T
        c0 = ca.DM(s.alpha0) - ca.sum2(a)
        phase = w[-1] * ca.DM(np.outer(np.arange(1, N + 1), np.arange(s.steps + 1) * s.dt))
        return ca.repmat(c0, 1, s.steps + 1) + a @ ca.cos(phase) + b @ ca.sin(phase)

    def bounds(self):
        s = self.problem.settings
        lb = np.r_[np.full(self.n_coefficients, -np.inf), OMEGA_MIN]
        ub = np.r_[np.full(self.n_coefficients, np.inf), omega_max(self.harmonics, s.dt)]
        return lb, ub

    def to_gait(self, w, name: str = "gait") -> FourierGait:
        w = np.asarray(w, dtype=float).ravel()
        a, b = self.coefficients(w)
        return FourierGait(c0=np.asarray(self.problem.settings.alpha0) - a.sum(axis=1), a=a, b=b,
                           omega=w[-1], name=name)

    def from_gait(self, gait: FourierGait) -> np.ndarray:
        """w of a gait with at most N harmonics (zero-padded). Its offsets are recomputed from
        alpha(0) = alpha0, so a gait that does not start at alpha0 is shifted to do so."""
        N, nj = self.harmonics, self.n_joints
        if gait.harmonics > N:
            raise ValueError(f"a gait with {gait.harmonics} harmonics cannot seed N = {N}")
        if gait.n_joints != nj:
            raise ValueError(f"a gait of {gait.n_joints} joints cannot seed a swimmer of {nj}")
        a, b = np.zeros((nj, N)), np.zeros((nj, N))
        a[:, :gait.harmonics], b[:, :gait.harmonics] = gait.a, gait.b
        return np.r_[a.ravel(), b.ravel(), gait.omega]

    def coefficients(self, w) -> tuple[np.ndarray, np.ndarray]:
        """(a, b) of w, each (n_joints, N) rad."""
        w = np.asarray(w, dtype=float)
        N, nj = self.harmonics, self.n_joints
        return w[:nj * N].reshape(nj, N), w[nj * N:2 * nj * N].reshape(nj, N)

    def shapes(self, w) -> np.ndarray:
        """alpha(t_k), (T + 1, n_joints)."""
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
        self.solvers = {warm: ca.nlpsol("fourier", "ipopt", {"x": w, "f": -ret, "g": g}, {
            "print_time": False, "ipopt": {
                **IPOPT_OPTIONS, "max_iter": 5 * MAX_ITER,
                "hessian_approximation": "limited-memory",
                **({"mu_init": WARM_MU} if warm else {}), **(ipopt or {})}})
            for warm in (False, True)}
        T, nj = s.steps, params.n_joints
        self.lbg = np.r_[np.full(nj * T, -s.alpha_bound), np.full(nj * T, -s.v_bound)]
        self.lbx, self.ubx = params.bounds()

    def solve(self, w0, omega=None, warm=False):
        """(w, stats) from the start w0 (see :func:`swimbench.optim.problem.solve_ipopt`); with
        ``omega``, the frequency held there (w0's own replaced); ``warm``: w0 is a converged
        solution, so IPOPT starts with the small barrier parameter ``WARM_MU``."""
        lbx, ubx, w0 = _held(self.lbx, self.ubx, w0, omega)
        return solve_ipopt(self.solvers[warm], x0=w0, lbx=lbx, ubx=ubx, lbg=self.lbg,
                           ubg=-self.lbg)


class LiftedNLP:
    """The multiple-shooting transcription plus the rows A = F(w); exact sparse Hessian."""

    name = "lifted, exact Hessian"

    def __init__(self, params: FourierParameters, ipopt: dict | None = None):
        self.params = params
        w = ca.MX.sym("w", params.n)
        shapes = ca.vec(params.samples(w)[:, 1:])                         # alpha_1 .. alpha_T
        self.transcription = tr = Transcription(params.problem, shapes=(w, shapes))
        self.solvers = {warm: ca.nlpsol("fourier", "ipopt", tr.nlp, {
            "print_time": False, **tr.derivatives,
            "ipopt": {**IPOPT_OPTIONS, "max_iter": MAX_ITER,
                      **({"mu_init": WARM_MU} if warm else {}), **(ipopt or {})}})
            for warm in (False, True)}
        wl, wu = params.bounds()
        self.lbx, self.ubx = tr.bounds(wl, wu)

    def solve(self, w0, omega=None, warm=False):
        """(w, stats) from the start w0; ``omega`` and ``warm`` as :meth:`ReducedNLP.solve`."""
        tr, s = self.transcription, self.params.problem.settings
        lbx, ubx, w0 = _held(self.lbx, self.ubx, w0, omega)
        actions = np.diff(self.params.shapes(w0), axis=0) / s.dt
        x, stats = solve_ipopt(self.solvers[warm], x0=np.r_[tr.initial(actions), w0], lbx=lbx,
                               ubx=ubx, lbg=0, ubg=0)
        return x[tr.n_core:], stats


def _held(lbx, ubx, w0, omega):
    """The bounds and the start with the frequency (the last variable) held at ``omega`` (None:
    as given)."""
    w0 = np.asarray(w0, dtype=float)
    if omega is None:
        return lbx, ubx, w0
    lb, ub = np.array(lbx, dtype=float), np.array(ubx, dtype=float)
    lb[-1] = ub[-1] = omega
    return lb, ub, np.r_[w0[:-1], omega]


def swept(solve, w0, omegas) -> list[tuple[np.ndarray, dict]]:
    """Continuation in omega: ``solve(w_start, omega)`` (an NLP's :meth:`LiftedNLP.solve`) with
    the frequency held at each of ``omegas`` in turn, each started from the solution before (the
    first from w0). The (w, stats) of every held solve, up to and including the first that fails.
    (The held solves start cold: started warm, with ``WARM_MU``, from the neighbouring solution,
    one in three of them ran to ``MAX_ITER``, and IPOPT's primal-dual warm start is measured in the
    module docstring.)"""
    path, w = [], np.asarray(w0, dtype=float)
    for omega in omegas:
        w_held, stats = solve(w, omega)
        path.append((w_held, stats))
        if not stats["success"]:
            break
        w = w_held
    return path


def sweep_omegas(omega: float, lo: float, hi: float) -> list[list[float]]:
    """The two paths of held frequencies from an optimum at ``omega``: up and down in steps of
    ``SWEEP_STEP`` of it, ``SWEEP_STEPS`` each, stopping at the bounds [lo, hi]."""
    steps = np.arange(1, SWEEP_STEPS + 1) * SWEEP_STEP
    return [[float(o) for o in omega * (1 + sign * steps) if lo <= o <= hi] for sign in (1, -1)]


def path_maxima(start_value: float, values: list) -> list[int]:
    """Indices of the local maxima of a path of held returns (None: failed) that begins at an
    optimum of return ``start_value``; the path's last point counts if it is still rising."""
    v = [start_value] + [-math.inf if x is None else x for x in values]
    return [i - 1 for i in range(1, len(v))
            if v[i] > -math.inf and v[i] >= v[i - 1] and (i == len(v) - 1 or v[i] >= v[i + 1])]


FORMULATIONS = {"reduced": ReducedNLP, "lifted": LiftedNLP}


# -- initial guesses -----------------------------------------------------------------------------

def _fit(params: FourierParameters, a, b, speed: float) -> np.ndarray:
    """w of a loop given by unit-frequency coefficients (a, b) (n_joints x N) centred on 0: shifted
    in phase to start at its point nearest alpha0 (the offsets c0 then take up the small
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
    move = cos @ a.T + sin @ b.T - a.sum(axis=1)            # alpha(phase) - alpha0, (phases, nj)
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
    first and, for N >= 3, squarer loops (a third harmonic of -1/6); with more joints, the
    travelling wave alpha_j = A_j cos(x + (j - 1) lag), every joint after the first at the second
    one's amplitude (the serpenoid's form, :func:`swimbench.gaits.serpenoid`). Random:
    coefficients with standard deviation 0.5 / k for harmonic k. Each is started at its point
    nearest alpha0, fitted into the box and timed (:func:`_fit`): near the speed limit (90 %, or
    60 % in alternate structured ones, which the energy task may prefer; a random 70-95 % for the
    random ones).
    """
    N, nj = params.harmonics, params.n_joints
    amax = params.problem.settings.alpha_max
    structured = _structured_options(N)
    rng = np.random.default_rng(seed)
    scale = 0.5 * amax / np.arange(1, N + 1)
    guesses, n_struct, n_random = [], 0, 0
    for j in range(count):
        if j % 2 == 0 and n_struct < len(structured):
            amp, lag, ratio, square = structured[n_struct]
            a, b = np.zeros((nj, N)), np.zeros((nj, N))
            waves = [(amp * amax, 0.0)] + [(ratio * amp * amax, i * lag) for i in range(1, nj)]
            for i, (A, phi) in enumerate(waves):
                # A cos(x + phi) = A cos(phi) cos(x) - A sin(phi) sin(x), and -A/6 cos 3(x + phi)
                a[i, 0], b[i, 0] = A * math.cos(phi), -A * math.sin(phi)
                if square:
                    a[i, 2], b[i, 2] = -A / 6 * math.cos(3 * phi), A / 6 * math.sin(3 * phi)
            label = f"loop A={amp:g} lag={lag:.2f} ratio={ratio:g}" + (" square" if square else "")
            guesses.append((label, _fit(params, a, b, 0.9 if n_struct % 2 == 0 else 0.6)))
            n_struct += 1
        else:
            a, b = rng.normal(size=(nj, N)) * scale, rng.normal(size=(nj, N)) * scale
            guesses.append((f"random {n_random}", _fit(params, a, b, rng.uniform(0.7, 0.95))))
            n_random += 1
    return guesses


def shift_phase(params: FourierParameters, w, phase: float) -> np.ndarray:
    """w of the same loop entered at another point: alpha(t) = alpha0 - L(phase) + L(omega t +
    phase), with L the loop's oscillating part. The loop is translated so that it still passes
    through alpha0 at t = 0."""
    N = params.harmonics
    w = np.asarray(w, dtype=float)
    a, b = params.coefficients(w)
    k = np.arange(1, N + 1)
    a2 = a * np.cos(k * phase) + b * np.sin(k * phase)
    b2 = b * np.cos(k * phase) - a * np.sin(k * phase)
    return np.r_[a2.ravel(), b2.ravel(), w[-1]]


class Scanner:
    """The scan in omega that times each start before IPOPT sees it.

    For a start w it evaluates the objective of ``params``' problem (the reduced form, one
    batched evaluation of the episode per point; in a multi-resolution search the coarse time
    grid's) at every phase shift of ``SCAN_PHASES`` (:func:`shift_phase`) times every frequency
    omega = f v_max / r for f in ``SCAN_SPEEDS``, r the loop's largest d alpha / d phase (so f is
    the fraction of the speed limit the fastest joint reaches), plus w itself; it keeps the best
    point that stays within the limits. The return ripples in omega (the episode cuts the last
    period at a phase set by omega) with a period of about 2 pi / 40 s = 0.16 rad/s; the scan is
    finer than that, so each start begins on the best ripple it sees rather than on the one its
    frequency happened to fall into.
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
            a, b = params.coefficients(shifted)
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


def run_task(nlp, task):
    """One task of the search, (kind, w0, omegas): ``"solve"`` from w0 and ``"polish"`` from a
    converged w0 return (w, stats), ``"sweep"`` the list of :func:`swept` along ``omegas``."""
    kind, w0, omegas = task
    if kind == "sweep":
        return swept(nlp.solve, w0, omegas)
    return nlp.solve(w0, None, kind == "polish")


def _run_in_worker(task):
    return run_task(_WORKER_NLP, task)


def _solve_all(nlp, tasks: list, jobs: int):
    """The results of :func:`run_task` for every task, in order; with ``jobs`` > 1 in that many
    forked processes, which inherit the built NLP (each task is independent and deterministic,
    so the results are the same as in one process)."""
    global _WORKER_NLP
    if jobs <= 1 or len(tasks) <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        yield from (run_task(nlp, task) for task in tasks)
        return
    _WORKER_NLP = nlp
    try:
        with multiprocessing.get_context("fork").Pool(min(jobs, len(tasks))) as pool:
            yield from pool.imap(_run_in_worker, tasks, chunksize=1)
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
    return np.r_[r * w[:params.n_coefficients], w[-1]], r


class _Search:
    """The bookkeeping of one search: solves (memoised), their records, and the candidates.

    ``nlp`` solves on the search's grid, ``fine_nlp`` (multi-resolution only) on the true one;
    every solution is recorded as its gait replayed on the true grid (``problem``, ``params``)."""

    def __init__(self, problem, params, nlp, jobs, log, memo, key, fine_nlp=None):
        self.problem, self.params, self.nlp, self.jobs, self.log = problem, params, nlp, jobs, log
        self.fine_nlp = fine_nlp
        self.memo, self.key = ({} if memo is None else memo), key
        self.records, self.candidates = [], []

    def solve(self, entries: list[dict], fine: bool = False) -> list[list[dict]]:
        """Run each entry's task, in order: a dict with ``label``, ``stage``, ``w0`` and ``kind``
        (:func:`run_task`; default ``"solve"``) with, for a sweep, its ``omegas``; on the true
        grid if ``fine``, else on the search's. Returns each entry's records (one per solve; a
        sweep's, one per held frequency)."""
        nlp = self.fine_nlp if fine else self.nlp
        tasks = [(e.get("kind", "solve"), e["w0"], tuple(e.get("omegas", ()))) for e in entries]
        keys = [(self.key, fine, kind, w0.tobytes(), omegas) for kind, w0, omegas in tasks]
        todo = [i for i, k in enumerate(keys) if k not in self.memo]
        for i, result in zip(todo, _solve_all(nlp, [tasks[i] for i in todo], self.jobs)):
            self.memo[keys[i]] = result
        out = []
        for entry, (kind, _, omegas), k in zip(entries, tasks, keys):
            solutions = self.memo[k] if kind == "sweep" else [self.memo[k]]
            labels = ([f"{entry['label']}, omega {o:.4f} held" for o in omegas]
                      if kind == "sweep" else [entry["label"]])
            out.append([self._record(entry, label, w, stats)
                        for label, (w, stats) in zip(labels, solutions)])
        return out

    def _record(self, entry: dict, label: str, w, stats: dict) -> dict:
        """The record of one solve (replayed, and a candidate if it succeeded), logged."""
        record = {"label": label, "stage": entry["stage"], **stats, "return": None}
        if "way" in entry:
            record["way"] = entry["way"]
        if "scan" in entry:
            record["scan"] = entry["scan"]
        if "from" in entry and entry["stage"] == "fine":
            record["polished_from"] = entry["from"]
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
        return record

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

    def distinct_optima(self, count: int) -> list[tuple[float, np.ndarray, str | None]]:
        """The ``count`` best solved optima (free solves: a sweep's held points are not optima),
        each more than ``REACHED_TOL`` from the others, as (return, w, way): ``way`` is the
        direction of the sweep a polished optimum was found by (else None)."""
        solved = sorted(((r["return"], self.params.from_gait(FourierGait.from_dict(r["gait"])),
                          r.get("way"))
                         for r in self.records if r["success"] and r["stage"] != "sweep"),
                        key=lambda c: -c[0])
        chosen = []
        for value, w, way in solved:
            if all(abs(value - v) > REACHED_TOL * abs(v) for v, _, _ in chosen):
                chosen.append((value, w, way))
            if len(chosen) == count:
                break
        return chosen


def optimise(problem: Problem, harmonics: int, *, starts: int = STARTS, seed: int = 0,
             warm_start=None, formulation: str = "lifted", ipopt: dict | None = None,
             jobs: int = 1, log=None, scan: bool = True, refine: int = REFINE,
             coarse: int = COARSE, memo: dict | None = None) -> dict:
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
    :param coarse: search on a grid up to this many times coarser (:func:`coarse_factor`), then
        polish the ``FINE_POLISH`` best distinct optima on the true grid (1: search on the true
        grid throughout). Every record is a gait replayed on the true grid either way.
    :param memo: a dict that keeps every solve, keyed by the problem, N, the options and the
        start; a later call with the same dict reuses them (the convergence study's nested
        start counts). The result is the same with or without it.
    :return: the result record (the keys of ``fourier-*.json``, see :mod:`swimbench.optim`).
    :raises OptimisationError: if IPOPT fails on every start.
    """
    for name, value, least in (("harmonics", harmonics, 1), ("starts", starts, 1),
                               ("refine", refine, 0), ("coarse", coarse, 1)):
        if not is_int(value) or value < least:
            raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
    harmonics, starts, refine = int(harmonics), int(starts), int(refine)
    began = time.perf_counter()
    factor = coarse_factor(problem.settings.steps, harmonics, int(coarse))
    params = FourierParameters(problem, harmonics)                # the true grid: every record
    build = time.perf_counter()
    grid = params if factor == 1 else FourierParameters(coarsened(problem, factor), harmonics)
    nlp = FORMULATIONS[formulation](grid, ipopt)
    fine_nlp = None if factor == 1 else FORMULATIONS[formulation](params, ipopt)
    scanner = Scanner(grid) if scan else None
    build = time.perf_counter() - build
    warm = [] if warm_start is None else (
        [warm_start] if isinstance(warm_start, FourierGait) else list(warm_start))
    key = (problem.swimmer_name, problem.task, repr(problem.settings),
           harmonics, formulation, repr(sorted((ipopt or {}).items())), factor)
    search = _Search(problem, params, nlp, jobs, log, memo, key, fine_nlp)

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
        search.keep(f"{label} (unsolved) kept", w0)
        if scanner is not None:
            entry["w0"], entry["scan"] = scanner.scan(w0)
            search.keep(f"{label} (scanned, unsolved) kept", entry["w0"])
        entries.append(entry)
    search.solve(entries)

    copied, refine = set(), min(refine, starts)  # one start has one optimum to copy
    lo, hi = grid.bounds()  # the sweeps' held frequencies stay within the search grid's bounds
    for _ in range(REFINE_ROUNDS if refine else 0):
        before = search.best()
        fresh = [o for o in search.distinct_optima(refine) if round(o[0], 6) not in copied]
        copies, sweeps = [], []
        for rank, (value, w, came) in enumerate(fresh):
            copied.add(round(value, 6))
            copies += [{"label": f"copy of {value:.4f}, phase {phase:.2f}", "stage": "copy",
                        "w0": shift_phase(params, w, phase)} for phase in REFINE_PHASES]
            if rank < CONTINUE:  # an optimum a sweep found is swept on the way it came, not back
                sweeps += [{"label": f"sweep of {value:.4f} {way}", "stage": "sweep",
                            "kind": "sweep", "w0": w, "omegas": omegas, "from": value,
                            "way": way}
                           for way, omegas in zip(("up", "down"),
                                                  sweep_omegas(w[-1], lo[-1], hi[-1]))
                           if omegas and came in (None, way)]
        if not copies:
            break
        paths = search.solve(sweeps + copies)[:len(sweeps)]  # the long sweeps first
        search.solve([{"label": f"polish of {path[i]['label']}", "stage": "polish",
                       "kind": "polish", "way": entry["way"],
                       "w0": params.from_gait(FourierGait.from_dict(path[i]["gait"]))}
                      for entry, path in zip(sweeps, paths)
                      for i in path_maxima(entry["from"], [r["return"] for r in path])])
        if search.best() <= before * (1 + REACHED_TOL):
            break
    if fine_nlp is not None:
        search.solve([{"label": f"fine polish of {value:.4f}", "stage": "fine", "kind": "polish",
                       "w0": w, "from": value}
                      for value, w, _ in search.distinct_optima(FINE_POLISH)], fine=True)

    records = search.records
    if not any(r["success"] for r in records):
        statuses = sorted({r["status"] for r in records})
        raise OptimisationError(f"IPOPT failed on every start of {problem.swimmer_name} "
                                f"{problem.task} h{harmonics} ({', '.join(statuses)})")
    best_return, gait, score, best = max(search.candidates, key=lambda c: c[0])
    solved = [r["return"] for r in records if r["success"]]
    gait = FourierGait(gait.c0, gait.a, gait.b, gait.omega,
                       name=f"optimal-{harmonics}-{problem.swimmer_name}-{problem.task}"
                       + links_tag(problem.links))
    objective = reduced_return(problem, params, params.from_gait(gait))
    reached = count_reached(records, best_return, REACHED_TOL, lambda r: r["success"],
                            lambda r: r["stage"] not in ("sweep", "fine"))
    return {
        "kind": "fourier", "swimmer": problem.swimmer_name, "task": problem.task,
        "links": problem.links, "harmonics": harmonics, "gait": gait.to_dict(),
        "return": best_return, "distance_m": score["distance_m"], "penalty": score["penalty"],
        "objective": objective, "replay_error": abs(objective - best_return) / abs(best_return),
        "bfg_return": problem.bfg_return, "ratio_to_bfg": best_return / problem.bfg_return,
        "active_constraints": problem.active_constraints(score["alpha"], score["actions"]),
        "ipopt": {"status": best["status"], "iterations": best["iterations"],
                  "wall_time_s": sum(r["wall_time_s"] for r in records), "build_time_s": build,
                  "elapsed_s": time.perf_counter() - began, "jobs": jobs,
                  "formulation": nlp.name + ("" if factor == 1 else
                                             f", searched on a {factor}x coarser grid")},
        "starts": {"count": len(records), "generated": starts, "warm": len(warm),
                   "copies": sum(r["stage"] == "copy" for r in records),
                   "sweeps": sum(r["stage"] == "sweep" for r in records),
                   "polishes": sum(r["stage"] == "polish" for r in records),
                   "solved": len(solved),
                   "reached_best": int(reached),
                   "spread": (max(solved) - min(solved)) / abs(best_return),
                   "returns": [r["return"] for r in records], "details": records,
                   "seed": seed, "best_label": best["label"],
                   "search": {"scan": scan, "refine": refine, "scan_phases": len(SCAN_PHASES),
                              "scan_speeds": list(SCAN_SPEEDS),
                              "sweep": ({"continue": CONTINUE, "step": SWEEP_STEP,
                                         "steps": SWEEP_STEPS, "warm_mu": WARM_MU}
                                        if refine else None),
                              "coarse": factor,
                              "fine_polish": FINE_POLISH if factor > 1 else 0,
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

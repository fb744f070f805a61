"""The optimal-control problem behind the reference optima: the environment's episode, as CasADi.

One problem is a swimmer ("low" or "high"), a task ("distance" or "energy") and the protocol's
:class:`Settings` (a protocol variant's, :meth:`Settings.of`), which also hold the swimmer's link
count N (3, the benchmark's, by default; the shapes and actions below then have N - 1 rows). Its objective is **the environment's
own episode return**: for an action sequence a_0 .. a_{T-1} (rad/s) applied from g = 0,
alpha = alpha0,

    R = s (x_T - x_0) - [energy task] beta sum_k ||a_k||^2   (or beta sum_k ||a_k||, the
                                                              variant's plain-norm penalty),

with x_k the world x (m) after k steps of :func:`swimbench.mechanism.step_expr` (the same RK4 step the
environment takes) and s = :func:`swimbench.dynamics.distance_scale`. The limits |a_k| <= v_max
and |alpha_k| <= alpha_max are constraints here, not the environment's clips, so R is smooth; a
solution that satisfies them replays in the environment with both clips inactive, and its return
there is the optimiser's objective.

**How the 1000 steps are evaluated.** The swimmer's body velocity depends on the shape alone
(xi = -A(alpha) alpha_dot), so the step is left-invariant: the step from pose g equals g composed
with the step from the identity,

    step(g, alpha, a) = g * delta(alpha, a),   delta(alpha, a) = step_expr((0, 0, 0, alpha), a)[:3],

exactly (the RK4 stages rotate with g; :func:`swimbench.mechanism.step_expr` is applied unchanged to
the identity pose). With theta_k = delta_theta_0 + ... + delta_theta_{k-1}, the world increment
of step k is R(theta_k) (delta_x, delta_y). The episode is therefore one ``map`` of the small SX
function ``delta`` over the 1000 steps plus a cumulative sum, not a 1000-deep chain of steps;
``tests/test_optim.py`` checks it against ``mapaccum`` of the full step and against the
environment. Two forms are built on it:

* the **reduced form** (:meth:`Problem.episode_return_expr`): the return as a function of the
  shape samples alpha_0 .. alpha_T. It evaluates a Fourier gait's objective exactly, and is the
  NLP of the L-BFGS variant of the Fourier optimiser (kept for the measurement that decided
  against it, :mod:`swimbench.optim.fourier`);
* the **lifted form** (:class:`Transcription`): multiple shooting in which the actions, the shapes
  and the headings theta_k are all variables, tied by alpha_{k+1} = alpha_k + dt a_k and
  theta_{k+1} = theta_k + delta_theta(alpha_k, a_k). Every term then involves one step's five
  numbers z_k = (theta_k, alpha_k, a_k) (2N - 1 for N links), so the Jacobian and the Hessian of
  the Lagrangian are block-sparse with 5 x 5 blocks; they are assembled here from per-step
  derivative functions (:func:`step_functions`) and handed to IPOPT. With the rows alpha_k =
  F_k(w) added it is the Fourier optimiser's NLP; without them, the free-form ceiling's.

The per-step functions are SX, turned into C once per swimmer and cached (the same cache and
compiler as :mod:`swimbench.kernels`; the first build takes a while, every later one is a cache
hit). Compiled, the step, its Jacobian and its Hessian mapped over the 1000 steps run several times
(up to about twenty times) faster than in CasADi's virtual machine, which is used instead when there
is no C compiler (``benchmarks/bench_optim.py`` measures the solves).
"""

from __future__ import annotations

import functools
import hashlib
import math
import time
from dataclasses import asdict, dataclass, replace

import casadi as ca
import numpy as np

from swimbench import kernels
from swimbench.checks import is_int
from swimbench.dynamics import distance_scale, episode_return, rollout
from swimbench.gaits import GaitPolicy, bfg
from swimbench.mechanism import step_expr
from swimbench.model import make_swimmer
from swimbench.protocol import (ALPHA_MAX, BETA, DT, EPISODE_STEPS, LINKS, V_MAX, alpha0_for,
                                check_penalty, check_task, energy_penalty, links_tag,
                                reward)  # links_tag: re-exported for the optimiser's modules
from swimbench.variants import SWIMMER_FIELDS, Variant

#: Relative margin by which the optimiser's bounds sit inside the environment's limits, so that
#: IPOPT's final constraint tolerance can never make a saved solution touch a clip: a limit of
#: 1.0 rad is imposed as 1 - 1e-9 rad. It moves an optimum by about 1e-9 relative.
MARGIN = 1e-9

#: A limit counts as active where the trajectory is within this relative distance of it.
ACTIVE_TOL = 1e-6

#: The plain-norm penalty beta ||a|| has no derivative at a = 0; inside the NLP it is smoothed to
#: beta sqrt(||a||^2 + eps^2) with this eps (rad/s), which differs from beta ||a|| by at most
#: beta eps per step (at a = 0) and by beta eps^2 / (2 ||a||) elsewhere. Every reported return and
#: objective is the exact one (the replay, :meth:`Transcription.exact_objective`).
NORM_SMOOTHING = 1e-4

#: IPOPT statuses that count as a solved start.
SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

#: IPOPT options shared by every solve here.
IPOPT_OPTIONS = {
    "print_level": 0, "sb": "yes",
    # the limits are the environment's clips: never relax them (MARGIN keeps IPOPT inside)
    "bound_relax_factor": 0.0,
    # AMD ordering: about half of MUMPS' default time per iteration on the reduced Fourier form
    "mumps_pivot_order": 0,
}


class OptimisationError(RuntimeError):
    """IPOPT failed on every start: there is no optimum to report."""


def solve_ipopt(solver: ca.Function, **args) -> tuple[np.ndarray, dict]:
    """Call an IPOPT ``nlpsol`` and return (x, {status, success, iterations, wall_time_s})."""
    start = time.perf_counter()
    sol = solver(**args)
    seconds = time.perf_counter() - start
    stats = solver.stats()
    status = stats.get("return_status", "unknown")
    return np.asarray(sol["x"]).ravel(), {"status": status, "success": status in SOLVED,
                                          "iterations": int(stats.get("iter_count", 0)),
                                          "wall_time_s": seconds}


@dataclass(frozen=True)
class Settings:
    """The protocol's limits and episode (the paper protocol, docs/design.md).

    :param alpha_max: joint limit, rad (must exceed |alpha0|, or the start is infeasible).
    :param v_max: joint speed limit, rad/s.
    :param dt: step, s.
    :param steps: steps per episode.
    :param beta: energy-penalty weight (energy task only).
    :param alpha0: initial shape, rad, one angle per joint (``None``: the protocol's start of a
        ``links``-link swimmer, :func:`swimbench.protocol.alpha0_for`).
    :param link_density: high-Re link density, kg/m^2 (``None``: massless links; see
        :func:`swimbench.model.make_swimmer`).
    :param link_length: low-Re link length, m (``None``: the paper's 0.3 m).
    :param drag_ratio: low-Re lateral-to-longitudinal drag ratio (``None``: the paper's 2).
    :param penalty: the energy penalty's form, ``"squared"`` (beta ||a||^2) or ``"norm"``.
    :param links: the swimmer's link count N (N - 1 joints), a swimmer parameter as the link
        density is.
    """

    alpha_max: float = ALPHA_MAX
    v_max: float = V_MAX
    dt: float = DT
    steps: int = EPISODE_STEPS
    beta: float = BETA
    alpha0: tuple[float, ...] | None = None
    link_density: float | None = None
    link_length: float | None = None
    drag_ratio: float | None = None
    penalty: str = "squared"
    links: int = LINKS

    @classmethod
    def of(cls, variant: Variant | None, links: int = LINKS) -> "Settings":
        """The settings of a protocol variant (:class:`swimbench.variants.Variant`; ``None``: the
        default protocol) for a ``links``-link swimmer. Its observation setting concerns the
        learners only."""
        v = Variant.make(variant)
        return cls(alpha_max=v.alpha_max, v_max=v.v_max, penalty=v.penalty, links=links,
                   **{k: getattr(v, k) for k in SWIMMER_FIELDS})

    def __post_init__(self):
        for name in ("alpha_max", "v_max", "dt"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (math.isfinite(self.beta) and self.beta >= 0):
            raise ValueError(f"beta must be a non-negative finite number, got {self.beta!r}")
        if not is_int(self.steps) or self.steps < 2:
            raise ValueError(f"steps must be an integer >= 2, got {self.steps!r}")
        check_penalty(self.penalty)
        # positive numbers, or a ValueError naming the field
        Variant(**{k: getattr(self, k) for k in SWIMMER_FIELDS})
        if not is_int(self.links) or self.links < 2:
            raise ValueError(f"links must be an integer >= 2, got {self.links!r}")
        alpha0 = alpha0_for(self.links) if self.alpha0 is None else self.alpha0
        object.__setattr__(self, "alpha0", tuple(float(a) for a in alpha0))
        if len(self.alpha0) != self.links - 1:
            raise ValueError(f"alpha0 must hold one angle per joint of the {self.links}-link "
                             f"swimmer ({self.links - 1}), got {len(self.alpha0)}")
        reach = max(abs(a) for a in self.alpha0)
        if self.alpha_max * (1 - MARGIN) <= reach:
            raise ValueError(f"joint limit {self.alpha_max:g} rad does not exceed |alpha0| = "
                             f"{reach:g} rad: the initial shape is infeasible")

    @property
    def alpha_bound(self) -> float:
        """The joint limit as imposed by the optimiser (``MARGIN`` inside), rad."""
        return self.alpha_max * (1 - MARGIN)

    @property
    def v_bound(self) -> float:
        """The speed limit as imposed by the optimiser (``MARGIN`` inside), rad/s."""
        return self.v_max * (1 - MARGIN)

    @property
    def n_joints(self) -> int:
        return self.links - 1

    def swimmer(self, fluid: str):
        """The swimmer of ``fluid`` these settings describe (:meth:`Variant.swimmer`)."""
        return Variant(**{k: getattr(self, k) for k in SWIMMER_FIELDS}).swimmer(fluid, self.links)

    def to_dict(self) -> dict:
        """As recorded in the result files; the swimmer's fields, ``penalty`` and ``links`` only
        when they are not the default protocol's (so the files of the default protocol read as
        before; every result record also names its ``links`` at the top)."""
        data = {**asdict(self), "alpha0": list(self.alpha0), "margin": MARGIN}
        for key in (*SWIMMER_FIELDS, "penalty", "links"):
            if data[key] == getattr(Settings, key):
                del data[key]
        return data


# -- per-step functions, compiled once per swimmer -----------------------------------------------

def _tag(swimmer, dt: float) -> str:
    key = repr((tuple(swimmer.params.tolist()), swimmer.n_joints, float(dt)))
    return hashlib.sha256(key.encode()).hexdigest()[:10]


@functools.lru_cache(maxsize=None)
def _step_functions(params: tuple, dt: float, compiled: bool,
                    built: tuple) -> dict[str, ca.Function]:
    # only for its connection, rebuilt from the keywords that built it; checked below
    swimmer = make_swimmer(**dict(built))
    if tuple(swimmer.params.tolist()) != params:
        raise ValueError("the optimiser supports the swimmers of make_swimmer(...) only")
    tag = _tag(swimmer, dt)
    nj = swimmer.n_joints
    alpha, action = ca.SX.sym("alpha", nj), ca.SX.sym("action", nj)
    delta = step_expr(swimmer.connection_sx, ca.vertcat(0, 0, 0, alpha), action, dt)[:3]
    increment = ca.Function(f"sb{tag}_increment", [alpha, action], [delta])
    # one step of the lifted form: z = (theta, alpha_1 .. alpha_nj, a_1 .. a_nj) -> (world dx,
    # dtheta); (theta, alpha_1, alpha_2, a_1, a_2) for three links
    z = ca.SX.sym("z", 1 + 2 * nj)
    d = step_expr(swimmer.connection_sx, ca.vertcat(0, 0, 0, z[1:1 + nj]), z[1 + nj:], dt)
    phi = ca.vertcat(ca.cos(z[0]) * d[0] - ca.sin(z[0]) * d[1], d[2])
    weights = ca.SX.sym("weights", 2)
    stage = ca.Function(f"sb{tag}_stage", [z], [phi])
    stage_jac = ca.Function(f"sb{tag}_stage_jac", [z], [ca.densify(ca.jacobian(phi, z))])
    stage_hess = ca.Function(f"sb{tag}_stage_hess", [z, weights],
                             [ca.densify(ca.hessian(ca.dot(weights, phi), z)[0])])
    # the reverse derivatives are there for CasADi's own AD: the reduced form's gradient, and the
    # gradient of the Lagrangian that IPOPT's interface evaluates once at the solution
    funcs = [increment, increment.reverse(1), stage, stage.reverse(1), stage_jac, stage_hess]
    gen = ca.CodeGenerator(f"sb{tag}_optim.c", {"with_header": False})
    for f in funcs:
        gen.add(f)
    short = {"increment": increment, "stage": stage, "stage_jac": stage_jac,
             "stage_hess": stage_hess}
    if not compiled:
        return short
    path = kernels.compile_shared_library(gen.dump())  # cached by a hash of its source
    if path is None:
        return short
    return {key: ca.external(f.name(), str(path)) for key, f in short.items()}


def step_functions(swimmer, dt: float = DT, compiled: bool = True) -> dict[str, ca.Function]:
    """The per-step CasADi functions of ``swimmer`` (compiled C when a compiler is available).

    With ``compiled=False`` they are the SX functions themselves, which CasADi can differentiate
    further (the tests check the hand-assembled derivatives against them).

    * ``increment(alpha, a) -> (dx, dy, dtheta)``: one step from the identity pose, in the body
      frame at the start of the step (m, m, rad); with its reverse derivative, so that the reduced
      form has an exact gradient;
    * ``stage(z) -> (world dx, dtheta)`` for z = (theta, alpha, a), and its Jacobian ``stage_jac``
      (2 x 5) and weighted Hessian ``stage_hess(z, w)`` = Hessian of w . stage(z) (5 x 5); for N
      links z has 2N - 1 numbers and the blocks are that wide.
    """
    built = dict(swimmer.settings, n_links=swimmer.n_links, fluid=swimmer.fluid)
    return _step_functions(tuple(swimmer.params.tolist()), float(dt), bool(compiled),
                           tuple(sorted(built.items())))


# -- the problem ---------------------------------------------------------------------------------

class Problem:
    """One swimmer and task under :class:`Settings`; the pieces every optimiser shares.

    :param swimmer: ``"low"`` or ``"high"``.
    :param task: ``"distance"`` or ``"energy"``.
    :param settings: limits, episode and link count.
    :param compiled: use the compiled per-step functions (``False``: the SX ones, for tests).
    """

    def __init__(self, swimmer: str, task: str, settings: Settings | None = None, *,
                 compiled: bool = True):
        self.swimmer_name = swimmer
        self.task = check_task(task)
        self.settings = settings or Settings()
        self.swimmer = self.settings.swimmer(swimmer)
        self.scale = distance_scale(swimmer)
        #: the penalty weight inside the objective: beta for the energy task, 0 for distance
        self.beta = self.settings.beta if task == "energy" else 0.0
        #: the penalty's form: ``"squared"`` (beta ||a||^2) or ``"norm"`` (beta ||a||)
        self.penalty = self.settings.penalty
        self.compiled = compiled
        self.functions = step_functions(self.swimmer, self.settings.dt, compiled)

    @property
    def steps(self) -> int:
        return self.settings.steps

    @property
    def links(self) -> int:
        """The swimmer's link count N."""
        return self.settings.links

    @property
    def n_joints(self) -> int:
        return self.settings.n_joints

    def episode_return_expr(self, alpha):
        """The return as a CasADi expression of the shape samples (reduced form).

        :param alpha: n_joints x (T + 1) expression, alpha_k at t_k = k dt (column 0 must be
            alpha0).
        :return: (return, distance in m, sum of ||a_k||^2), with a_k the secant velocities (the
            return's penalty in the settings' form).
        """
        s = self.settings
        velocity = (alpha[:, 1:] - alpha[:, :-1]) / s.dt
        delta = self.functions["increment"].map(s.steps)(alpha[:, :-1], velocity)
        heading = ca.horzcat(0, ca.cumsum(delta[2, :-1], 1))  # theta_k before step k
        distance = ca.sum2(ca.cos(heading) * delta[0, :] - ca.sin(heading) * delta[1, :])
        effort = ca.sumsqr(velocity)
        value = reward(distance, energy_penalty(velocity, s.beta, s.penalty), scale=self.scale,
                       task=self.task)
        return value, distance, effort

    @functools.cached_property
    def bfg_return(self) -> float:
        """The BFG gait's return on this problem (the paper's baseline; for N links its serpenoid,
        :func:`swimbench.gaits.bfg`)."""
        return self.evaluate(GaitPolicy(bfg(self.links), self.settings.dt)
                             .actions(self.steps))["return"]

    def evaluate(self, actions) -> dict:
        """Replay an action sequence (T, n_joints) in the protocol, clips and all (the
        environment's :class:`swimbench.dynamics.Dynamics`).

        :return: ``return``, ``distance_m``, ``penalty`` (beta sum ||a||^2 of the applied actions,
            or beta sum ||a||, reported for both tasks), ``states`` (T + 1, 3 + n_joints),
            ``applied`` (T, n_joints) and ``clipped``
            (largest |applied - requested| action, rad/s: 0 when no clip acted).
        """
        s = self.settings
        actions = np.asarray(actions, dtype=float)
        run = rollout(self.swimmer, actions, alpha0=s.alpha0, dt=s.dt, alpha_max=s.alpha_max,
                      v_max=s.v_max)
        score = episode_return(run["dx"], run["applied"], fluid=self.swimmer_name, task=self.task,
                               beta=s.beta, penalty=s.penalty)
        clipped = float(np.max(np.abs(run["applied"] - actions))) if len(actions) else 0.0
        return {**score, "states": run["states"], "applied": run["applied"], "clipped": clipped}

    def active_constraints(self, alpha, actions) -> dict:
        """Which limits a trajectory touches: samples within ``ACTIVE_TOL`` (relative) of a limit.

        :param alpha: (T + 1, n_joints) shapes, rad; :param actions: (T, n_joints) rad/s.
        """
        s = self.settings
        joint = np.abs(alpha) >= s.alpha_max * (1 - ACTIVE_TOL)
        speed = np.abs(actions) >= s.v_max * (1 - ACTIVE_TOL)
        return {"tolerance": ACTIVE_TOL,
                "joint_limit": {"samples": int(joint.sum()), "of": int(joint.size),
                                "per_joint": joint.sum(axis=0).tolist(),
                                "max_abs_alpha": float(np.max(np.abs(alpha)))},
                "speed_limit": {"steps": int(speed.sum()), "of": int(speed.size),
                                "per_joint": speed.sum(axis=0).tolist(),
                                "max_abs_action": float(np.max(np.abs(actions)))}}


def exact_coarsenings(steps: int, coarse: int) -> list[int]:
    """The coarsening factors R = 1 .. ``coarse`` that cut an episode of ``steps`` steps into
    whole coarse steps (R divides ``steps``); 1 is always one."""
    return [r for r in range(1, max(1, int(coarse)) + 1) if steps % r == 0]


def coarsened(problem: Problem, factor: int) -> Problem:
    """The same swimmer and task on a time grid ``factor`` times coarser (the optimisers' search
    grid): the step ``factor`` dt, ``steps / factor`` steps (the same episode duration, so the
    return's ripple in omega stays where it is) and the penalty weight ``factor`` beta (the
    penalty is summed per step). ``factor`` must divide the steps."""
    s = problem.settings
    if not is_int(factor) or factor < 1 or s.steps % factor:
        raise ValueError(f"a coarsening must be an integer dividing the {s.steps} steps, "
                         f"got {factor!r}")
    return Problem(problem.swimmer_name, problem.task,
                   replace(s, dt=factor * s.dt, steps=s.steps // factor, beta=factor * s.beta),
                   compiled=problem.compiled)


def count_reached(records: list[dict], best: float, tol: float, solved, searched) -> int:
    """How many solves reached the ``best`` return: those within ``tol`` (relative) of it or,
    when it was reached by polishes on the true grid (records with ``polished_from``), the
    ``searched`` solves that ended at any optimum such a polish came from. ``solved(r)``: record
    r has a return; ``searched(r)``: r is a solve on the search's own grid."""
    near = [r for r in records if solved(r) and r["return"] >= best - tol * abs(best)]
    origins = [r["polished_from"] for r in near if r.get("polished_from") is not None]
    if not origins:
        return len(near)
    return sum(any(abs(r["return"] - o) <= tol * abs(o) for o in origins)
               for r in records if solved(r) and searched(r))


# -- the lifted form -----------------------------------------------------------------------------

def _triangle(n: int) -> list[tuple[int, int]]:
    """The upper triangle of an n x n matrix, column by column: (0, 0), (0, 1), (1, 1), ..."""
    return [(i, j) for j in range(n) for i in range(j + 1)]


@functools.lru_cache(maxsize=None)
def _smoothed_norm(n: int = LINKS - 1) -> ca.Function:
    """a (n,) -> (sqrt(|a|^2 + eps^2), its gradient (n,), its Hessian's upper triangle
    (n (n + 1) / 2,) in the order of :func:`_triangle`: (0, 0), (0, 1), (1, 1) for two joints),
    with eps = ``NORM_SMOOTHING``."""
    a = ca.SX.sym("a", n)
    value = ca.sqrt(ca.dot(a, a) + NORM_SMOOTHING**2)
    hess = ca.hessian(value, a)[0]
    return ca.Function("smoothed_norm", [a], [value, ca.gradient(value, a),
                                              ca.vertcat(*[hess[i, j] for i, j in _triangle(n)])])

def _sparse(rows, cols, values, shape):
    """A sparse MX from unique (row, col) triplets; ``values`` is an MX column, one per triplet."""
    rows, cols = np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64)
    order = np.lexsort((rows, cols))  # CasADi stores nonzeros column by column
    pattern = ca.Sparsity.triplet(shape[0], shape[1], rows[order].tolist(), cols[order].tolist())
    if pattern.nnz() != len(rows):
        raise AssertionError("duplicate entries in a sparse pattern")
    return ca.MX(pattern, values[order.tolist()])


class Transcription:
    """Multiple shooting of the episode with exact sparse derivatives (the lifted form).

    Variables, in this order: the actions V = a_0 .. a_{T-1} (2T, rad/s), the shapes
    A = alpha_1 .. alpha_T (2T, rad) and the headings Theta = theta_1 .. theta_{T-1} (T - 1, rad);
    alpha_0 = alpha0 and theta_0 = 0 are constants. Then the variables w of ``shapes``, if given.
    (Three links; with n joints read nT for 2T, and each step's z_k has 1 + 2n numbers.)

    Constraints (all equalities): alpha_{k+1} - alpha_k - dt a_k = 0 (2T rows, linear),
    theta_{k+1} - theta_k - delta_theta(z_k) = 0 (T - 1 rows), then the 2T rows of ``shapes``.
    The limits are simple bounds on V and A.

    Objective (minimised): -(s sum_k world_dx(z_k) - beta sum_k ||a_k||^2), i.e. minus the return;
    with the plain-norm penalty beta sum_k sqrt(||a_k||^2 + eps^2) (``NORM_SMOOTHING``) in place of
    beta sum_k ||a_k||, whose exact value :meth:`exact_objective` gives.

    :param problem: the :class:`Problem`.
    :param shapes: optional ``(w, F)``: a symbolic column w of extra variables and an
        expression F(w) of the nT shapes (alpha_1 .. alpha_T, in the order of A); adds the rows
        A - F(w) = 0 (the Fourier gait). Their derivatives come from CasADi's AD on this small
        graph; those of the steps from :func:`step_functions`.
    """

    def __init__(self, problem: Problem, shapes=None):
        self.problem = problem
        s = problem.settings
        T = s.steps
        self.steps = T
        nj = self.n_joints = problem.n_joints        # 2 for three links
        nz = 1 + 2 * nj                               # numbers of one step's z_k: 5
        self.n_core = 2 * nj * T + (T - 1)
        f = problem.functions
        # index of each variable of step k's z_k in X (-1: a constant)
        k = np.arange(T)
        idx = np.empty((nz, T), dtype=np.int64)
        idx[0] = np.where(k > 0, 2 * nj * T + k - 1, -1)                    # theta_k
        for i in range(nj):
            idx[1 + i] = np.where(k > 0, nj * T + nj * (k - 1) + i, -1)      # alpha_k
            idx[1 + nj + i] = nj * k + i                                     # a_k
        self.index = idx

        n_extra = 0 if shapes is None else shapes[0].numel()
        self.n = self.n_core + n_extra
        X = ca.MX.sym("X", self.n)
        V = ca.reshape(X[:nj * T], nj, T)
        A = ca.reshape(X[nj * T:2 * nj * T], nj, T)
        Th = X[2 * nj * T:self.n_core].T
        Z = ca.vertcat(ca.horzcat(0, Th), ca.horzcat(ca.DM(s.alpha0), A[:, :-1]), V)
        scale, beta = problem.scale, problem.beta

        phi = f["stage"].map(T)(Z)                                      # 2 x T
        norm = problem.penalty == "norm"
        if norm:  # per step: sqrt(|a|^2 + eps^2), its gradient and its Hessian's upper triangle
            effort, effort_grad, effort_hess = _smoothed_norm(nj).map(T)(V)  # 1, nj, tri x T
            objective = -scale * ca.sum2(phi[0, :]) + beta * ca.sum2(effort)
        else:
            objective = -scale * ca.sum2(phi[0, :]) + beta * ca.sumsqr(V)
        exact = (-scale * ca.sum2(phi[0, :]) + beta * ca.sum2(ca.sqrt(ca.sum1(V * V)))
                 if norm else None)
        alpha_all = ca.horzcat(ca.DM(s.alpha0), A)
        theta_all = ca.horzcat(0, Th)
        g_shape = ca.vec(alpha_all[:, 1:] - alpha_all[:, :-1] - s.dt * V)
        g_heading = (Th - theta_all[:, :-1] - phi[1, :-1]).T
        constraints = [g_shape, g_heading]
        self.n_rows_core = nj * T + (T - 1)

        # gradient of the objective: each variable belongs to at most one step
        jac = f["stage_jac"].map(T)(Z)                                  # 2 x nz T, [k-th 2 x nz]
        jac_obj = ca.reshape(jac[0, :], nz, T)                          # d world_dx / d z_k
        jac_con = ca.reshape(jac[1, :], nz, T)                          # d dtheta / d z_k
        valid = idx >= 0
        flat = np.flatnonzero(valid.ravel(order="F"))                   # entries of vec(nz x T)
        target = idx.ravel(order="F")[flat]
        grad = ca.MX(self.n, 1)
        grad[target.tolist()] = -scale * ca.vec(jac_obj)[flat.tolist()]
        grad[:nj * T] += beta * ca.vec(effort_grad) if norm else 2 * beta * ca.vec(V)
        grad = ca.densify(grad)

        # Jacobian of the constraints: constant part (shape rows, +-1 of the heading rows) plus
        # the per-step derivative of dtheta
        rows, cols, vals = [], [], []
        r = np.arange(nj * T)
        kk, ii = r // nj, r % nj
        rows += [r, r]
        cols += [nj * T + nj * kk + ii, nj * kk + ii]                       # alpha_{k+1}, a_k
        vals += [np.ones(nj * T), -s.dt * np.ones(nj * T)]
        later = kk > 0
        rows.append(r[later])
        cols.append(nj * T + nj * (kk[later] - 1) + ii[later])              # alpha_k
        vals.append(-np.ones(later.sum()))
        h = np.arange(T - 1)                                                # heading row of step h
        rows.append(nj * T + h)
        cols.append(2 * nj * T + h)                                         # theta_{h+1}
        vals.append(np.ones(T - 1))
        jac_const = ca.DM.triplet(np.concatenate(rows).tolist(), np.concatenate(cols).tolist(),
                                  np.concatenate(vals), self.n_rows_core, self.n)
        # varying part: row nT + k, columns idx[:, k] (theta_k's -1 is folded in below)
        step_of = np.repeat(np.arange(T - 1), nz).reshape(T - 1, nz).T     # nz x (T-1)
        var_valid = valid[:, :T - 1]
        entry = np.flatnonzero(var_valid.ravel(order="F"))
        var_rows = nj * T + step_of.ravel(order="F")[entry]
        var_cols = idx[:, :T - 1].ravel(order="F")[entry]
        var_vals = -ca.vec(jac_con[:, :T - 1])[entry.tolist()]
        theta_entry = (np.arange(nz * (T - 1)) % nz == 0)[entry]            # d/d theta_k: -1 - 0
        var_vals = var_vals - ca.DM(theta_entry.astype(float))
        jac_var = _sparse(var_rows, var_cols, var_vals, (self.n_rows_core, self.n))
        jac_g = jac_const + jac_var

        # Hessian of the Lagrangian (upper triangle): sigma f + lambda^T g
        sigma = ca.MX.sym("sigma")
        lam = ca.MX.sym("lam", self.n_rows_core + (0 if shapes is None else nj * T))
        lam_heading = ca.horzcat(lam[nj * T:self.n_rows_core].T, 0)         # step T-1: no row
        weights = ca.vertcat(-scale * sigma * ca.DM.ones(1, T), -lam_heading)
        blocks = f["stage_hess"].map(T)(Z, weights)                         # nz x nz T
        pairs = [(a, b) for a in range(nz) for b in range(nz)]
        hr, hc, hsrc = [], [], []
        for a, b in pairs:
            ia, ib = idx[a], idx[b]
            keep = (ia >= 0) & (ib >= 0) & (ia <= ib)
            hr.append(ia[keep])
            hc.append(ib[keep])
            hsrc.append(nz * (nz * np.arange(T)[keep] + b) + a)            # vec(nz x nz T) entry
        hsrc = np.concatenate(hsrc)
        hess = _sparse(np.concatenate(hr), np.concatenate(hc), ca.vec(blocks)[hsrc.tolist()],
                       (self.n, self.n))
        if norm:  # step k's nj x nj block on a_k, its upper triangle (0, 0), (0, 1), (1, 1), ..
            kn = nj * np.arange(T)
            rows_e = np.stack([kn + i for i, _ in _triangle(nj)], axis=1).ravel()
            cols_e = np.stack([kn + j for _, j in _triangle(nj)], axis=1).ravel()
            hess = hess + _sparse(rows_e, cols_e, beta * sigma * ca.vec(effort_hess),
                                  (self.n, self.n))
        else:
            v_diag = np.arange(nj * T)
            hess = hess + ca.DM.triplet(v_diag.tolist(), v_diag.tolist(),
                                        2 * beta * np.ones(nj * T), self.n, self.n) * sigma

        if shapes is not None:
            w_sym, f_sym = shapes                   # rows A - F(w) = 0, vec order of A
            jac_w = ca.Function("shapes_jac", [w_sym], [f_sym, ca.jacobian(f_sym, w_sym)])
            lam_w = type(w_sym).sym("lam_w", nj * T)
            hess_w = ca.Function("shapes_hess", [w_sym, lam_w],
                                 [ca.triu(ca.hessian(-ca.dot(lam_w, f_sym), w_sym)[0])])
            W = X[self.n_core:]
            f_val, f_jac = jac_w(W)
            constraints.append(X[nj * T:2 * nj * T] - f_val)
            eye = ca.DM.eye(nj * T)
            jac_g = ca.vertcat(jac_g, ca.horzcat(ca.MX(nj * T, nj * T), eye,
                                                 ca.MX(nj * T, T - 1), -f_jac))
            hess = hess + ca.diagcat(ca.MX(self.n_core, self.n_core),
                                     hess_w(W, lam[self.n_rows_core:]))
        g = ca.vertcat(*constraints)
        self.n_rows = g.numel()
        p = ca.MX.sym("p", 0)
        self.nlp = {"x": X, "f": objective, "g": g}
        self.derivatives = {
            "grad_f": ca.Function("grad_f", [X, p], [objective, grad]),
            "jac_g": ca.Function("jac_g", [X, p], [g, jac_g]),
            "hess_lag": ca.Function("hess_lag", [X, p, sigma, lam], [ca.triu(hess)]),
        }
        self.trajectory = ca.Function("trajectory", [X], [objective, g])
        self._exact = ca.Function("exact_objective", [X], [exact]) if norm else None
        self._X = X

    def exact_objective(self, x) -> float:
        """The objective at x with the exact penalty (for the plain-norm penalty, beta ||a_k||
        rather than its smoothed form; otherwise the NLP's own objective): minus the return."""
        if self._exact is None:
            return float(self.trajectory(x)[0])
        return float(self._exact(x))

    def bounds(self, extra_lb=(), extra_ub=()):
        """(lbx, ubx) with the limits as simple bounds (``MARGIN`` inside) and free headings."""
        s, T, nj = self.problem.settings, self.steps, self.n_joints
        ub = np.concatenate([np.full(nj * T, s.v_bound), np.full(nj * T, s.alpha_bound),
                             np.full(T - 1, np.inf), np.asarray(extra_ub, dtype=float)])
        lb = np.concatenate([-ub[:self.n_core], np.asarray(extra_lb, dtype=float)])
        return lb, ub

    def initial(self, actions) -> np.ndarray:
        """The core variables of an action sequence (T, n_joints), from the exact rollout of its
        shapes and headings (no clipping: the caller passes feasible actions)."""
        actions = np.asarray(actions, dtype=float)
        s = self.problem.settings
        alpha = np.asarray(s.alpha0) + s.dt * np.cumsum(actions, axis=0)   # alpha_1 .. alpha_T
        shapes = np.vstack([s.alpha0, alpha[:-1]])
        d = np.asarray(self.problem.functions["increment"].map(self.steps)(shapes.T, actions.T))
        theta = np.cumsum(d[2])[:-1]                                       # theta_1 .. theta_{T-1}
        return np.concatenate([actions.ravel(), alpha.ravel(), theta])

    def actions(self, x) -> np.ndarray:
        """The action sequence (T, n_joints) of a variable vector."""
        nj = self.n_joints
        return np.asarray(x, dtype=float).ravel()[:nj * self.steps].reshape(self.steps, nj)

"""Model-predictive control on the nominal model: a receding-horizon IPOPT controller as a policy.

At every environment step (dt = 0.04 s) the controller observes (alpha_1, alpha_2, theta, t),
solves one nonlinear programme over the next H steps and applies the first action of its plan.
The programme is the environment's own, on the NOMINAL swimmer (``make_swimmer(fluid)``; for an
N-link swimmer, ``links=N``: its N - 1 joint angles and velocities in place of two, the
observation (alpha_1 .. alpha_{N-1}, theta, t), the serpenoid as default reference):

* variables: the actions a_0 .. a_{H-1} (rad/s), the shapes alpha_1 .. alpha_H (rad) and the
  headings theta_1 .. theta_H (rad), tied by alpha_{k+1} = alpha_k + dt a_k and
  theta_{k+1} = theta_k + delta_theta(alpha_k, a_k) (multiple shooting, as
  :class:`swimbench.optim.problem.Transcription`); alpha_0, theta_0 are the observation;
* limits as simple bounds: |a_k| <= v_max and |alpha_k| <= alpha_max, ``MARGIN`` inside, so the
  plan never touches the environment's clips;
* objective (maximised): the task's reward over the horizon, exactly as the environment scores it,
  sum_k [s world_dx(theta_k, alpha_k, a_k) - (energy task) beta ||a_k||^2], plus a terminal term.

Only the shape and the heading are observed, and that is all the dynamics need: they are
invariant under translations (the step from pose g is g composed with the step from the identity),
so the position never enters the plan; the heading enters only through the rotation of each
step's displacement into the world frame.

**The terminal term: the reference gait's value-to-go.** A horizon of a fraction of a gait period
sees no reason to keep swimming: maximising distance over H steps drives the joints into the box
corners and leaves them there. The terminal term hands the plan the value of the reference gait
(the Fourier-N optimum, or BFG) continued from the end of the horizon, at the phase that matches
the time t_H = t + H dt:

    V(theta_H, alpha_H) = s [R(theta_H - theta_g(t_H)) (P_g(T) - P_g(t_H))]_x
                          - w ||alpha_H - alpha_g(t_H)||^2,

where alpha_g, theta_g and P_g are the gait's shape, heading and world position when it is played
from the protocol's start, and T is the end of the episode. The first part is exact when the
swimmer ends the horizon on the gait's loop at the matching phase (left-invariance: the rest of the
episode is the gait's remaining displacement, rotated by the heading error); the second pulls the
shape back onto the loop, with weight w (reward per rad^2, :data:`ALPHA_WEIGHT`). Near the end of
the episode the steps past T are masked out of the reward and the terminal term is dropped (the
plan is then the exact remaining problem). The energy task's future penalty of the gait is a
constant and is left out.

**Measured choice** (``benchmarks/bench_mpc.py``, ``benchmarks/results/mpc.json``; low Re,
distance, full episode, the Fourier-3 optimum as reference; it returns 322.1 open loop, the
ceiling 422.2, BFG 111.05). With H = 10 and no terminal term the controller swims 47.3, below BFG:
the greedy plans pin the joints in the corners of the box. With the terminal term, w = 10 gives
149.5, w = 100 gives 394.9 and w = 1000 gives 395.2: a weak pull lets the shape drift off the loop,
where the value-to-go is wrong; above about 100 the return no longer depends on w, so
:data:`ALPHA_WEIGHT` = 100. At w = 100 the horizon matters little: H = 5, 10, 20, 40 give 391.9,
394.9, 399.0 and 407.9, i.e. the controller closes 70-86 % of the gap between the Fourier-3 gait
and the ceiling whichever horizon. The solve time grows with H (the recorded per-step times), and
H = 10 (:data:`HORIZON`, 0.4 s, 4-13 % of the reference gaits' periods of 3-9.5 s) keeps the
worst step's CPU time at a small fraction of the 40 ms of real time, which leaves room for the
scheduling delays of a loaded machine; the longer horizons buy 1-3 %.

**Warm start and speed.** Each solve starts from the previous plan shifted by one step, its last
action taken from the reference gait (the first solve, or one after a jump in time, starts from the
gait's own actions), projected onto the limits from the observed shape. The NLP is MX over a
``map`` of the per-step SX function of :func:`swimbench.optim.problem.step_functions`, so CasADi's
AD gives the exact sparse Hessian while the generated C holds one copy of each step derivative
(an SX graph of the whole horizon inlines H copies and took minutes to compile); its functions are
generated as C and compiled once per (swimmer, task, horizon) by
:func:`swimbench.kernels.compile_shared_library` (cached by a hash of the source), and IPOPT (MUMPS)
runs with a warm-start barrier parameter and an iteration cap (:data:`IPOPT_MPC`). If IPOPT stops
at the cap the plan it reached is used all the same (it is feasible: the limits are bounds, which
IPOPT never leaves) and the step is counted (``capped_steps``). The per-step solve time (wall clock
and CPU) and IPOPT's iterations are recorded for every step.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from swimbench import kernels
from swimbench.checks import is_int
from swimbench.dynamics import distance_scale, rollout
from swimbench.evaluation import run_episode
from swimbench.gaits import FourierGait, GaitPolicy, bfg
from swimbench.model import make_swimmer
from swimbench.optim.problem import IPOPT_OPTIONS, MARGIN, SOLVED, step_functions
from swimbench.protocol import (ALPHA_MAX, BETA, DT, EPISODE_STEPS, LINKS, V_MAX, check_links,
                                check_swimmer, check_task)

#: Default horizon, steps (see the module docstring and ``benchmarks/results/mpc.json``).
HORIZON = 10
#: Largest horizon accepted (the per-step solve grows with it; far beyond real time here).
MAX_HORIZON = 200
#: Weight w of the terminal pull onto the gait's loop, reward per rad^2.
ALPHA_WEIGHT = 100.0
#: Weight of ||a||^2 on the steps of a horizon that reach past the end of the episode (they earn
#: nothing; the small weight only keeps their actions determined).
IDLE_WEIGHT = 1e-6
#: IPOPT options of every MPC solve (on top of :data:`swimbench.optim.problem.IPOPT_OPTIONS`).
IPOPT_MPC = {"max_iter": 30, "tol": 1e-6, "mu_init": 1e-3, "warm_start_init_point": "yes",
             "warm_start_bound_push": 1e-6, "warm_start_mult_bound_push": 1e-6}

def _n_fixed(joints: int) -> int:
    """Parameters before the mask: theta0, alpha0 (joints), alpha_ref (joints), theta_ref,
    dP (2), on, weight; 10 for three links."""
    return 6 + 2 * joints


def _build_nlp(fluid: str, task: str, horizon: int, links: int = LINKS):
    """The NLP of one horizon (MX over a ``map`` of the per-step SX function, so the generated C
    holds one copy of each step derivative, not H) and the model's prediction Function, for the
    ``links``-link swimmer (J = links - 1 joints: x holds the actions (J H), the shapes (J H) and
    the headings (H))."""
    swimmer = make_swimmer(fluid, n_links=links)
    stage = step_functions(swimmer, DT, compiled=False)["stage"]  # z -> (world dx, dtheta)
    scale = distance_scale(fluid)
    beta = BETA if task == "energy" else 0.0
    H, J = horizon, links - 1
    fixed = _n_fixed(J)
    x = ca.MX.sym("x", (2 * J + 1) * H)
    p = ca.MX.sym("p", fixed + H)
    actions = ca.reshape(x[:J * H], J, H)
    shapes = ca.reshape(x[J * H:2 * J * H], J, H)                 # alpha_1 .. alpha_H
    headings = x[2 * J * H:(2 * J + 1) * H].T                      # theta_1 .. theta_H
    theta0, alpha0, alpha_ref = p[0], p[1:1 + J], p[1 + J:1 + 2 * J]
    theta_ref, d_ref, on, alpha_weight = p[1 + 2 * J], p[2 + 2 * J:4 + 2 * J], p[4 + 2 * J], \
        p[5 + 2 * J]
    mask = p[fixed:].T
    theta_all = ca.horzcat(theta0, headings)
    alpha_all = ca.horzcat(alpha0, shapes)
    z = ca.vertcat(theta_all[:, :-1], alpha_all[:, :-1], actions)
    phi = stage.map(H)(z)                                          # 2 x H
    effort = ca.sum1(actions ** 2)                                 # 1 x H
    reward = ca.sum2(mask * (scale * phi[0, :] - beta * effort)) \
        - IDLE_WEIGHT * ca.sum2((1 - mask) * effort)
    error = headings[-1] - theta_ref
    terminal = scale * (ca.cos(error) * d_ref[0] - ca.sin(error) * d_ref[1]) \
        - alpha_weight * ca.sumsqr(shapes[:, -1] - alpha_ref)
    g = ca.vertcat(ca.vec(shapes - alpha_all[:, :-1] - DT * actions),
                   (headings - theta_all[:, :-1] - phi[1, :]).T)
    nlp = {"x": x, "p": p, "f": -(reward + on * terminal), "g": g}

    # the model's prediction of a plan: forward rollout of the actions alone (single shooting)
    plan = ca.MX.sym("plan", J, H)
    alpha, theta, rewards, path = alpha0, theta0, [], []
    for k in range(H):
        d = stage(ca.vertcat(theta, alpha, plan[:, k]))
        rewards.append(scale * d[0] - beta * ca.sumsqr(plan[:, k]))
        alpha, theta = alpha + DT * plan[:, k], theta + d[1]
        path.append(ca.vertcat(alpha, theta))
    model = ca.Function("mpc_model", [p, plan], [ca.horzcat(*rewards), ca.horzcat(*path)])
    return nlp, model


@functools.lru_cache(maxsize=None)
def _solver(fluid: str, task: str, horizon: int, ipopt_items: tuple, links: int = LINKS):
    """(IPOPT solver, model Function), from compiled C when a compiler is available."""
    nlp, model = _build_nlp(fluid, task, horizon, links)
    opts = {"print_time": False, "ipopt": {**IPOPT_OPTIONS, **dict(ipopt_items)}}
    key = (fluid, task, horizon, ipopt_items) + (() if links == LINKS else (links,))
    tag = hashlib.sha256(repr(key).encode()).hexdigest()[:10]
    solver = ca.nlpsol(f"mpc{tag}", "ipopt", nlp, opts)
    with tempfile.TemporaryDirectory() as tmp:
        cwd = os.getcwd()
        os.chdir(tmp)  # generate_dependencies writes into the working folder
        try:
            solver.generate_dependencies(f"mpc{tag}.c")
            code = Path(f"mpc{tag}.c").read_text()
        finally:
            os.chdir(cwd)
    gen = ca.CodeGenerator(f"mpc{tag}_model.c", {"with_header": False})
    gen.add(model)
    def announce():  # the first solver of a (swimmer, task, horizon) takes a while to compile
        body = "" if links == LINKS else f" ({links} links)"
        print(f"swimbench: compiling the MPC solver for {fluid} Re{body} {task}, horizon {horizon} "
              f"(once: it is cached in {kernels.cache_dir()}); this takes a few seconds ...",
              file=sys.stderr, flush=True)

    library = kernels.compile_shared_library(code, on_compile=announce)
    model_library = kernels.compile_shared_library(gen.dump())
    if library is not None:
        solver = ca.nlpsol(f"mpc{tag}", "ipopt", str(library), opts)
    if model_library is not None:
        model = ca.external(model.name(), str(model_library))
    return solver, model


class MPCController:
    """Receding-horizon control on the nominal model, as a policy: obs (4,) -> action (2,) rad/s
    (an N-link swimmer's: obs (N + 1,) -> action (N - 1,)).

    :param swimmer: ``"low"`` or ``"high"`` (the nominal model the plans use).
    :param task: ``"distance"`` or ``"energy"``.
    :param horizon: H, steps per plan (1 to :data:`MAX_HORIZON`).
    :param gait: the reference gait (terminal value and warm start); BFG when ``None``.
    :param alpha_weight: w of the terminal pull onto the gait's loop, reward per rad^2.
    :param terminal: include the terminal term (``False``: the horizon's reward alone).
    :param steps: episode length the plans see (steps past it earn nothing), default 1000.
    :param ipopt: extra IPOPT options.
    :param links: the swimmer's link count, 3 to 6 (three: the benchmark's); the default
        reference is then its serpenoid, and a reference gait must have ``links`` - 1 joints.

    After each call, :attr:`last` holds the plan: ``actions`` (H, J), ``predicted`` (the model's
    reward of each planned step, H), ``status``, ``iterations``, ``wall_s``, ``cpu_s``.
    :attr:`times` collects (wall, cpu) seconds of every solve since :meth:`reset`, and
    :attr:`iterations` IPOPT's iteration counts.
    """

    def __init__(self, swimmer: str = "low", task: str = "distance", horizon: int = HORIZON,
                 gait: FourierGait | None = None, *, alpha_weight: float = ALPHA_WEIGHT,
                 terminal: bool = True, steps: int = EPISODE_STEPS, ipopt: dict | None = None,
                 links: int = LINKS):
        self.swimmer, self.task = check_swimmer(swimmer), check_task(task)
        self.links = check_links(links)
        if not is_int(horizon) or not 1 <= horizon <= MAX_HORIZON:
            raise ValueError(f"horizon must be an integer from 1 to {MAX_HORIZON}, got {horizon!r}")
        if not (isinstance(alpha_weight, (int, float)) and math.isfinite(alpha_weight)
                and alpha_weight >= 0):
            raise ValueError(f"alpha_weight must be a non-negative number, got {alpha_weight!r}")
        if not is_int(steps) or steps < 1:
            raise ValueError(f"steps must be a positive integer, got {steps!r}")
        self.horizon, self.steps = int(horizon), int(steps)
        self.gait = gait if gait is not None else bfg(self.links)
        if self.gait.n_joints != self.links - 1:
            raise ValueError(f"the reference gait {self.gait.name} has {self.gait.n_joints} "
                             f"joints; the {self.links}-link swimmer has {self.links - 1}")
        self.terminal = bool(terminal)
        options = {**IPOPT_MPC, **(ipopt or {})}
        self.solver, self.model = _solver(swimmer, task, self.horizon,
                                          tuple(sorted(options.items())), self.links)
        self.alpha_weight = float(alpha_weight)
        self.scale = distance_scale(swimmer)
        H, T, J = self.horizon, self.steps, self.links - 1
        self.joints, self._fixed = J, _n_fixed(J)
        policy = GaitPolicy(self.gait, DT)
        self._gait_actions = policy.actions(T + H)                     # (T + H, J)
        self._gait_alpha = self.gait(np.arange(T + H + 1) * DT)         # (T + H + 1, J)
        run = rollout(make_swimmer(swimmer, n_links=self.links), self._gait_actions[:T],
                      alpha0=self._gait_alpha[0])
        self._gait_pose = run["states"][:, :3]                           # (T + 1, 3) x, y, theta
        ub = np.r_[np.full(J * H, V_MAX * (1 - MARGIN)), np.full(J * H, ALPHA_MAX * (1 - MARGIN)),
                   np.full(H, np.inf)]
        self._lbx, self._ubx = -ub, ub
        self.reset()

    def reset(self) -> None:
        """Forget the previous plan and the recorded times (call before each episode)."""
        self._previous = None
        self._k = None
        self.times: list[tuple[float, float]] = []
        self.iterations: list[int] = []
        self.capped = 0
        self.last: dict = {}

    def parameters(self, obs) -> np.ndarray:
        """The NLP's parameter vector at observation ``obs`` = (alpha_1, alpha_2, theta, t)
        ((alpha_1 .. alpha_J, theta, t) for J joints)."""
        H, T, J = self.horizon, self.steps, self.joints
        k = int(round(float(obs[-1]) / DT))
        end = k + H
        p = np.zeros(self._fixed + H)
        p[0], p[1:1 + J] = obs[J], obs[:J]
        if self.terminal and end < T:
            x_g, y_g, theta_g = self._gait_pose[end]
            p[1 + J:1 + 2 * J] = self._gait_alpha[end]
            p[1 + 2 * J] = theta_g
            p[2 + 2 * J:4 + 2 * J] = self._gait_pose[T, :2] - (x_g, y_g)
            p[4 + 2 * J] = 1.0
        p[5 + 2 * J] = self.alpha_weight
        p[self._fixed:] = np.arange(k, end) < T
        return p

    def _project(self, alpha0, actions) -> np.ndarray:
        """``actions`` (H, J) clipped step by step as the environment would apply them."""
        out = np.empty_like(actions)
        alpha = np.asarray(alpha0, dtype=float).copy()
        lim, vlim = ALPHA_MAX * (1 - MARGIN), V_MAX * (1 - MARGIN)
        for j, a in enumerate(actions):
            a = np.clip(a, -vlim, vlim)
            a = np.clip(a, (-lim - alpha) / DT, (lim - alpha) / DT)
            out[j] = a
            alpha = alpha + DT * a
        return out

    def initial_guess(self, obs, p) -> np.ndarray:
        """The warm start: the shifted previous plan (or the gait's actions), then its rollout."""
        H, J = self.horizon, self.joints
        k = int(round(float(obs[-1]) / DT))
        if self._previous is not None and self._k == k - 1:
            tail = self._gait_actions[min(k + H - 1, len(self._gait_actions) - 1)]
            actions = np.vstack([self._previous[1:], tail])
        else:
            actions = self._gait_actions[k:k + H]
            if len(actions) < H:
                actions = np.vstack([actions, np.zeros((H - len(actions), J))])
        actions = self._project(obs[:J], actions)
        _, path = self.model(p, actions.T)
        path = np.asarray(path)
        return np.r_[actions.ravel(), path[:J].T.ravel(), path[J]]

    def plan(self, obs) -> dict:
        """Solve the horizon problem at ``obs``; returns :attr:`last` (see the class docstring)."""
        obs = np.asarray(obs, dtype=float)
        H, J = self.horizon, self.joints
        p = self.parameters(obs)
        x0 = self.initial_guess(obs, p)
        wall, cpu = time.perf_counter(), time.process_time()
        sol = self.solver(x0=x0, p=p, lbx=self._lbx, ubx=self._ubx, lbg=0, ubg=0)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        stats = self.solver.stats()
        x = np.asarray(sol["x"]).ravel()
        actions = self._project(obs[:J], x[:J * H].reshape(H, J))
        rewards, _ = self.model(p, actions.T)
        status = stats.get("return_status", "unknown")
        self.capped += status == "Maximum_Iterations_Exceeded"
        self.times.append((wall, cpu))
        self.iterations.append(int(stats.get("iter_count", 0)))
        self._previous, self._k = actions, int(round(obs[-1] / DT))
        self.last = {"actions": actions, "predicted": np.asarray(rewards).ravel() * p[self._fixed:],
                     "status": status, "success": status in SOLVED,
                     "iterations": int(stats.get("iter_count", 0)), "wall_s": wall, "cpu_s": cpu}
        return self.last

    def __call__(self, obs) -> np.ndarray:
        return self.plan(obs)["actions"][0].copy()

    def timing(self) -> dict:
        """Median and worst per-step solve time (wall clock and CPU), s, and IPOPT iterations, since
        :meth:`reset`."""
        if not self.times:
            raise ValueError("no step has been solved since the last reset")
        wall = [w for w, _ in self.times]
        cpu = [c for _, c in self.times]
        return {"steps": len(wall), "median_s": statistics.median(wall), "worst_s": max(wall),
                "cpu_median_s": statistics.median(cpu), "cpu_worst_s": max(cpu),
                "iterations_median": statistics.median(self.iterations),
                "iterations_max": max(self.iterations), "capped_steps": self.capped}


def mpc_episode(swimmer="low", task: str = "distance", horizon: int = HORIZON,
                gait: FourierGait | None = None, steps: int | None = None,
                links: int | None = None, **env_kwargs) -> dict:
    """Play one episode (or its first ``steps`` steps) of the MPC controller in the environment.

    :param swimmer: ``"low"`` or ``"high"``, or a :class:`swimbench.model.Swimmer` for the
        environment (a mismatched model): the controller always plans on the nominal swimmer of
        its fluid, with the environment swimmer's link count.
    :param links: for a fluid name, the swimmer's link count (default three); a Swimmer object
        carries its own, which ``links`` may only repeat.
    :param steps: play only the first ``steps`` steps of the 1000-step episode (the plans still
        see the whole episode).
    :param env_kwargs: passed to the environment (e.g. perturbations); the controller only observes
        and acts.
    :return: ``return``, ``distance_m``, ``penalty``, ``steps``, ``horizon``, ``gait`` (the
        reference's name), ``solve_s`` and ``solve_cpu_s`` (wall and CPU seconds of every step's
        solve) and :meth:`MPCController.timing`'s summary.
    """
    fluid = swimmer if isinstance(swimmer, str) else swimmer.fluid
    if not isinstance(swimmer, str):
        if links is not None and links != swimmer.n_links:
            raise ValueError(f"the swimmer has {swimmer.n_links} links, not links = {links}")
        links = swimmer.n_links
    links = LINKS if links is None else check_links(links)
    controller = MPCController(fluid, task, horizon, gait, links=links)
    if isinstance(swimmer, str) and links != LINKS:
        swimmer = make_swimmer(fluid, n_links=links)
    if steps is not None:
        if not is_int(steps) or steps < 1:
            raise ValueError(f"steps must be a positive integer, got {steps!r}")
        env_kwargs = {**env_kwargs, "max_steps": min(int(steps), env_kwargs.get("max_steps",
                                                                                EPISODE_STEPS))}
    result = run_episode(controller, swimmer, task, **env_kwargs)
    return {**result, "horizon": controller.horizon, "gait": controller.gait.name,
            "solve_s": [w for w, _ in controller.times],
            "solve_cpu_s": [c for _, c in controller.times], **controller.timing()}

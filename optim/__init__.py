"""swimbench.optim: the reference optima (``docs/design.md``, "Reference optima").

* :func:`optimise_fourier`: the Fourier-N optimal gait of one problem (swimmer x task), the best
  of a global search over IPOPT starts (:mod:`swimbench.optim.fourier`); its objective is the
  environment's own episode return.
* :func:`sweep_harmonics`: Fourier optima for N = 1, 2, ..., each warm-started from the previous
  one, so the return never decreases with N.
* :func:`optimise_ceiling`: the free-form optimal-control ceiling (all 2 x 1000 actions free),
  warm-started from Fourier optima, any action sequence and bang-bang box loops; never below its
  warm starts.
* :func:`write_result`: the JSON and the figure of a result, atomically.
* :func:`load_warm_start`: an action sequence or gait from a file.

Result files (``swimbench optimise`` writes them to ``results/optimise/`` by default):

``fourier-{swimmer}-{task}-h{N}.json`` (``fourier-{swimmer}-{task}-links{L}-h{N}.json`` for a
swimmer of L links other than three)
    ``kind`` ("fourier"), ``swimmer``, ``task``, ``links`` (the link count L), ``harmonics``, ``gait`` (a
    :class:`swimbench.gaits.FourierGait` dict: the file itself loads with ``FourierGait.load``
    and runs with ``swimbench evaluate FILE``), ``return`` (the gait replayed in the protocol),
    ``distance_m``, ``penalty`` (beta sum ||a||^2, both tasks), ``objective`` (the optimiser's
    value; ``replay_error`` is the relative difference, ~1e-12), ``bfg_return``,
    ``ratio_to_bfg``, ``active_constraints`` (samples at the joint limit, steps at the speed
    limit), ``ipopt`` (``status`` and ``iterations`` of the start that won, ``wall_time_s`` of
    all starts together, ``build_time_s``, ``formulation``), ``starts`` (``count``,
    ``reached_best``: solved starts within 1e-5 relative of the best (when the best is a polish
    on the true grid, the search's solves that ended at the optimum it was polished from),
    ``spread``: (best - worst) / best over solved starts, ``returns`` per solve, ``details`` per
    solve (its gait and its return replayed on the true grid, whichever grid it was solved on)
    with its ``stage``: "warm", "start", "copy", "sweep" (omega held, on a sweep's path),
    "polish" (a sweep's maximum freed) or "fine" (one of the best optima of a multi-resolution
    search polished on the true grid, with the return it was ``polished_from``), for a sweep and
    a polish its ``way`` ("up" or "down"), its omega ``scan`` (with the returns of the search's
    grid, coarse in a multi-resolution search) and, if its loop had to be shrunk
    into the bounds, ``shrunk_by``; ``generated``, ``warm``,
    ``copies``, ``sweeps``, ``polishes``, ``seed``, ``best_label`` and
    ``search``: the options of the search (``coarse``: the coarsening R of its time grid, 1
    for none, and ``fine_polish``) and ``converged_starts``, the default the convergence
    study chose), ``settings`` (alpha_max, v_max, dt, steps, beta, alpha0, margin, for a
    protocol variant its link_density and penalty, and links if not three) and ``versions``.
``ceiling-{swimmer}-{task}.json`` (``ceiling-{swimmer}-{task}-links{L}.json``)
    ``kind`` ("ceiling"), ``swimmer``, ``task``, ``links``, ``actions`` (1000 x 2, or 1000 x
    (L - 1), rad/s: what the
    environment applies; replaying them gives ``return``), ``return``, ``distance_m``,
    ``penalty``, ``objective``, ``warm_start`` (the start that won: label and return),
    ``warm_starts`` (all given, and the box loops), ``reached_best`` (polished solves within
    1e-5 of the best) of ``polished``, ``fourier_return`` (best Fourier warm start),
    ``ratio_fourier_to_ceiling``, ``bfg_return``, ``ratio_to_bfg``, ``active_constraints``,
    ``ipopt`` (with each solve), ``settings``, ``versions``.

Each has a figure beside it with the same stem (``.png``): the loop over the dA_x curvature map
with the BFG loop, the joint angles against time, and the path in the plane.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from swimbench.gaits import FourierGait
from swimbench.io import write_json
from swimbench.optim import ceiling, fourier
from swimbench.optim.figure import save_optimum_figure
from swimbench.optim.problem import OptimisationError, Problem, Settings, links_tag
from swimbench.protocol import ALPHA_MAX, EPISODE_STEPS, LINKS, V_MAX

__all__ = ["OptimisationError", "load_warm_start", "optimise_ceiling", "optimise_fourier",
           "result_path", "sweep_harmonics", "write_result"]


def _problem(swimmer: str, task: str, alpha_max: float, v_max: float, variant,
             links: int = LINKS) -> Problem:
    if variant is None:
        return Problem(swimmer, task, Settings(alpha_max=alpha_max, v_max=v_max, links=links))
    if (alpha_max, v_max) != (ALPHA_MAX, V_MAX):
        raise ValueError("give the limits either as alpha_max and v_max or in the variant")
    return Problem(swimmer, task, Settings.of(variant, links))


def optimise_fourier(swimmer: str = "low", task: str = "distance", harmonics: int = 3,
                     starts: int = fourier.STARTS, seed: int = 0, warm_start=None, *,
                     alpha_max: float = ALPHA_MAX, v_max: float = V_MAX, variant=None,
                     links: int = LINKS, ipopt: dict | None = None, jobs: int = 1, log=None,
                     **search) -> dict:
    """The Fourier-N optimal gait of one problem.

    :param swimmer: ``"low"`` or ``"high"``.
    :param task: ``"distance"`` or ``"energy"``.
    :param links: the swimmer's link count (3, the benchmark's; every joint gets N harmonics).
    :param harmonics: N >= 1.
    :param starts: generated starts (structured and random from ``seed``, alternating); the
        default is where the convergence study (``benchmarks/bench_optim_convergence.py``) found
        the best no longer moving with the starts or the seed.
    :param seed: seed of the random starts; the result is deterministic in it.
    :param warm_start: a :class:`FourierGait` (or a list) with at most N harmonics, solved from in
        addition; the result is never below it.
    :param alpha_max: joint limit, rad (must exceed |alpha0| = 0.6).
    :param v_max: speed limit, rad/s.
    :param variant: a protocol variant (:class:`swimbench.variants.Variant` or a dict of its
        fields) instead of ``alpha_max`` and ``v_max``: its limits, link density and penalty form.
    :param ipopt: extra IPOPT options.
    :param jobs: processes to solve the starts in (forked; the result does not depend on it).
    :param log: optional callable for one line of progress per start.
    :param search: further options of the search (``scan``, ``refine``, ``coarse``, ``memo``; see
        :func:`swimbench.optim.fourier.optimise`).
    :return: the record written to ``fourier-{swimmer}-{task}-h{N}.json`` (see the module
        docstring).
    :raises OptimisationError: if IPOPT fails on every start.
    """
    return fourier.optimise(_problem(swimmer, task, alpha_max, v_max, variant, links), harmonics,
                            starts=starts,
                            seed=seed, warm_start=warm_start, ipopt=ipopt, jobs=jobs, log=log,
                            **search)


def sweep_harmonics(swimmer: str = "low", task: str = "distance", harmonics=(1, 2, 3, 4, 5),
                    starts: int = fourier.STARTS, seed: int = 0, warm_start=None, *,
                    alpha_max: float = ALPHA_MAX, v_max: float = V_MAX, variant=None,
                    links: int = LINKS, ipopt: dict | None = None, jobs: int = 1, log=None,
                    **search) -> list[dict]:
    """Fourier optima for every N in ``harmonics`` (ascending), N seeded by the N - 1 optimum
    (zero-padded): the return never decreases with N. Arguments as :func:`optimise_fourier`."""
    return fourier.sweep(_problem(swimmer, task, alpha_max, v_max, variant, links), harmonics,
                         starts=starts,
                         seed=seed, warm_start=warm_start, ipopt=ipopt, jobs=jobs, log=log,
                         **search)


def optimise_ceiling(swimmer: str = "low", task: str = "distance", warm_starts=(), *,
                     alpha_max: float = ALPHA_MAX, v_max: float = V_MAX, variant=None,
                     links: int = LINKS, harmonics: int = 3, starts: int = fourier.STARTS,
                     ipopt: dict | None = None, log=None, jobs: int = 1, **search) -> dict:
    """The free-form ceiling of one problem.

    :param warm_starts: :class:`FourierGait` objects, result records (a Fourier record gives its
        best distinct local optima, solved through, and its lesser ones, screened:
        :func:`swimbench.optim.ceiling.split_fourier`; a ceiling or ``actions.json``
        record its actions), and (1000, 2) action arrays
        (rad/s), each optionally as a ``(label, item)`` pair. Without any, the
        Fourier-``harmonics`` optimum (``starts`` starts) is computed first and used. The
        bang-bang box loops (:func:`swimbench.optim.ceiling.box_loops`) are added to them.
    :param variant: a protocol variant, as for :func:`optimise_fourier`.
    :param links: the swimmer's link count, as for :func:`optimise_fourier`.
    :param jobs: processes to solve the warm starts in (forked; the result does not depend on it).
    :param search: further options (``loops``, ``screen_iter``, ``polish``; see
        :func:`swimbench.optim.ceiling.optimise`).
    :return: the record written to ``ceiling-{swimmer}-{task}.json`` (see the module docstring).
    :raises OptimisationError: if IPOPT fails from every warm start.
    """
    problem = _problem(swimmer, task, alpha_max, v_max, variant, links)
    warm, records = [], []
    for w in warm_starts:
        if not isinstance(w, dict):
            warm.append(w)
        elif "actions" in w:
            warm.append((f"{w.get('kind', 'record')} actions", np.asarray(w["actions"])))
        elif w.get("kind") == "fourier" and "return" in w:
            records.append(w)                    # its distinct optima: split_fourier
        else:
            warm.append(FourierGait.from_dict(w))
    through, screened = ceiling.split_fourier(records)
    warm += through
    search = {"screened": screened, **search}
    if not warm:
        warm = [FourierGait.from_dict(optimise_fourier(swimmer, task, harmonics, starts,
                                                       alpha_max=alpha_max, v_max=v_max,
                                                       variant=variant, links=links, ipopt=ipopt,
                                                       log=log, jobs=jobs)["gait"])]
    return ceiling.optimise(problem, warm, ipopt=ipopt, log=log, jobs=jobs, **search)


def result_path(out_dir, result: dict) -> Path:
    """Where :func:`write_result` puts the JSON of ``result`` (a record without ``links`` is a
    three-link swimmer's)."""
    problem = f"{result['swimmer']}-{result['task']}{links_tag(result.get('links', LINKS))}"
    stem = (f"fourier-{problem}-h{result['harmonics']}" if result["kind"] == "fourier"
            else f"ceiling-{problem}")
    return Path(out_dir) / f"{stem}.json"


def write_result(result: dict, out_dir) -> Path:
    """Write the JSON and the figure (same stem, ``.png``) of a result, each atomically.

    :return: the JSON's path.
    """
    path = result_path(out_dir, result)
    write_json(path, result)
    save_optimum_figure(result, path.with_suffix(".png"))
    return path


def _numbers(line: str) -> bool:
    """Whether a CSV line is all numbers (``1e-3`` is one: a letter alone does not make a
    header)."""
    try:
        [float(field) for field in line.split(",")]
    except ValueError:
        return False
    return True


def load_warm_start(path, steps: int = EPISODE_STEPS, joints: int = LINKS - 1):
    """An action sequence or a gait from a file, for ``--warm-start``.

    Accepted: a JSON object with ``"actions"`` (a list of [a1, a2] rows, as the learners'
    ``actions.json`` and the ceiling files hold; one column per joint), a gait JSON
    (``FourierGait``, or a result file with a ``"gait"``), a CSV of one column per joint (a header
    line is allowed), or a ``.npy`` array.

    :param steps: rows an action sequence must have (one per environment step).
    :param joints: joints of the swimmer: columns of an action sequence, rows of a gait's c0, a, b.
    :return: a :class:`FourierGait` (``joints`` joints, finite) or a finite array of shape
        (steps, joints), rad/s.
    :raises ValueError: for a missing, unreadable or malformed file: one line naming the file and
        what is wrong with it.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"warm start {path}: no such file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            actions = np.load(path, allow_pickle=False)
        elif suffix == ".csv":
            lines = path.read_text().strip().splitlines()
            skip = 1 if lines and not _numbers(lines[0]) else 0  # a header line
            actions = np.loadtxt(path, delimiter=",", skiprows=skip, ndmin=2)
        else:
            data = json.loads(path.read_text())
            if isinstance(data, dict) and "actions" in data:
                actions = np.asarray(data["actions"], dtype=float)
            else:
                gait = FourierGait.from_dict(data)
                if len(gait.c0) != joints:
                    raise ValueError(f"a gait of {len(gait.c0)} joints; this swimmer has {joints}")
                return gait
    except (OSError, json.JSONDecodeError, ValueError, TypeError) as err:
        what = " ".join(str(err).split()) or type(err).__name__  # numpy's messages span lines
        raise ValueError(f"warm start {path}: cannot read it ({what})") from None
    actions = np.asarray(actions, dtype=float)
    if actions.shape != (steps, joints):
        shape = " x ".join(map(str, actions.shape)) or "a scalar"
        raise ValueError(f"warm start {path}: expected {steps} rows of {joints} actions (one row "
                         f"per step, one column per joint), got {shape}")
    if not np.all(np.isfinite(actions)):
        raise ValueError(f"warm start {path}: {int(np.sum(~np.isfinite(actions)))} actions are "
                         f"NaN or infinite")
    return actions

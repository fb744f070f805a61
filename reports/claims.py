"""The paper's further claims, judged from the curves, the gaits and the optima, each naming the
numbers it rests on (the first three, from the table alone, are :mod:`swimbench.reports.verdicts`).

4. "For both the low and high Reynolds swimmers, our algorithm produced the best result [...]
   among all the methods we tested": the best small-range BGPS-on-BFG cell's whole 95 % interval
   lies above the mean of every other cell of the row. Judged twice: against the paper's methods
   (BFG, PPO, phase-DDPG, BGPS at the other ranges) and against every method here (with
   Optimal-N and BGPS on Optimal-N).
5. "Training tends to converge to a higher reward when the action range is between 0.1 and 0.2,
   but fails to converge when between 0.3 and 0.6" (figure 3, low-Re distance; judged in every
   problem): a run *converged* when its last :data:`WINDOW` evaluations vary by at most
   :data:`STEADY` of their mean (coefficient of variation); the claim holds in a problem when the
   small ranges' median last-window return is higher and a larger share of their runs converged.
6. Speed: the steps a run needs until its evaluation first reaches :data:`AHEAD` x BFG's return
   (the median over seeds; "never" counts as more than any finite count). It holds when small-range
   BGPS gets there in fewer steps than PPO and phase-DDPG.
7. Figure 4: the best low-Re BGPS gait is "similar to but improve[s] upon the baseline", with
   "varying of the relative phases and amplitudes". Measured on the best small-range BGPS run's
   recorded episode (low Re, distance): the first harmonic at BFG's frequency explains at least
   :data:`SIMILAR` of the joint angles' variance (similar), and its amplitudes or relative phase
   differ from BFG's by more than :data:`SHIFTED` (shifted).
8. The geometric claim that the optimal gaits span "a larger range for the low Reynolds case and a
   smaller range for the high Reynolds case": the Optimal-N loops' joint ranges (max - min of each
   joint over a period, or over the episode for a period longer than it; averaged over the two
   joints), low Re against high Re, per task.
"""

from __future__ import annotations

import math

import numpy as np

from swimbench import methods as registry
from swimbench.gaits import FourierGait, bfg
from swimbench.protocol import ALPHA0, DT, EPISODE_STEPS
from swimbench.reports.results import Results
from swimbench.reports.table import Cell, fmt
from swimbench.reports.verdicts import SMALL, Verdict, conclude, interval, non_positive_bfg

WINDOW = 10  #: evaluations at the end of a curve that show whether it converged
STEADY = 0.05  #: a converged run's last evaluations vary by at most this fraction of their mean
AHEAD = 1.05  #: the speed claim's target: this multiple of BFG's return
SIMILAR = 0.8  #: share of the joint angles' variance the BFG-frequency harmonic must explain
SHIFTED = 0.05  #: relative amplitude change, or phase change in rad, that counts as shifted
#: rad: two loops' mean joint ranges closer than this are the same (two gaits that both sweep the
#: joint limit's whole range differ by the optimiser's shrink into the bounds, about 1e-4 rad)
SAME_RANGE = 1e-3


def _small(method: str) -> bool:
    base, _, r = method.partition(":")
    return base == registry.BGPS.id and r != "" and float(r) <= SMALL + 1e-12


def _large(method: str) -> bool:
    base, _, r = method.partition(":")
    return base == registry.BGPS.id and r != "" and float(r) > SMALL + 1e-12


def _row(cells: list[Cell], s: str, t: str) -> list[Cell]:
    return [c for c in cells if (c.swimmer, c.task) == (s, t) and c.mean is not None]


def best_among(cells: list[Cell], problems, everyone: bool) -> Verdict:
    """Claim 4: the best small-range BGPS-on-BFG cell above every other cell's mean."""
    paper = {m.id for m in registry.all_methods() if m.paper}
    lines, held, missing = [], [], []
    for s, t in problems:
        row = [c for c in _row(cells, s, t) if everyone or c.method.split(":")[0] in paper]
        small = [c for c in row if _small(c.method)]
        if not small or len(row) == len(small):
            missing.append(f"{s}-{t} " + ("BGPS r<=0.2" if not small else "other methods"))
            continue
        best = max(small, key=lambda c: c.mean)
        rival = max((c for c in row if not _small(c.method)), key=lambda c: c.mean)
        ok = interval(best)[0] > rival.mean
        held.append(ok)
        lines.append(f"{s} Re {t}: {best.label} {fmt(best.mean)} (95% low end "
                     f"{fmt(interval(best)[0])}) vs best other {rival.label} {fmt(rival.mean)}: "
                     f"{'best' if ok else 'not best'}")
    scope = "every method here, with Optimal-N and BGPS-opt" if everyone else "the paper's methods"
    return conclude(f"BGPS with a small range is the best among {scope}", lines, held, missing)


def _last_window(curve) -> np.ndarray | None:
    if curve is None or len(curve["return"]) < WINDOW:
        return None
    return curve["return"][-WINDOW:]


def convergence(res: Results, problems, action_ranges) -> Verdict:
    """Claim 5 from the curves of BGPS on BFG."""
    small = [registry.BGPS.column(r) for r in action_ranges if r <= SMALL + 1e-12]
    large = [registry.BGPS.column(r) for r in action_ranges if r > SMALL + 1e-12]
    lines, held, missing = [], [], []
    for s, t in problems:
        groups = []
        for methods in (small, large):
            windows = [w for m in methods for tr in res.trials.get((s, t, m), [])
                       if tr.finished for w in [_last_window(tr.curve())] if w is not None]
            groups.append(windows)
        if not groups[0] or not groups[1]:
            missing.append(f"{s}-{t} BGPS curves of {WINDOW}+ evaluations at "
                           + ("r<=0.2" if not groups[0] else "r>=0.3"))
            continue
        level = [float(np.median([w.mean() for w in g])) for g in groups]
        steady = [float(np.mean([w.std() <= STEADY * abs(w.mean()) for w in g])) for g in groups]
        ok = level[0] > level[1] and steady[0] > steady[1]
        held.append(ok)
        lines.append(f"{s} Re {t}: last-{WINDOW} median r<=0.2 {fmt(level[0])} vs r>=0.3 "
                     f"{fmt(level[1])}; converged {steady[0]:.0%} vs {steady[1]:.0%}: "
                     f"{'as claimed' if ok else 'not as claimed'}")
    claim = "Small ranges converge higher; large ranges fail to converge (from the curves)"
    if not small or not large:
        return Verdict(claim, "cannot be judged", ["needs ranges both <= 0.2 and >= 0.3"])
    return conclude(claim, lines, held, missing)


def steps_to_reach(curve, target: float) -> float:
    """The first evaluation's step count at which the return reaches ``target`` (inf: never)."""
    hits = np.flatnonzero(curve["return"] >= target)
    return float(curve["steps"][hits[0]]) if hits.size else math.inf


#: The learners from scratch that small-range BGPS races in :func:`speed`, by name.
RIVALS = {"PPO": [registry.PPO.id], "phase-DDPG": [registry.PHASE_DDPG.id]}


def speed(res: Results, problems, action_ranges, rivals=("PPO", "phase-DDPG"),
          claim: str | None = None) -> Verdict:
    """Claim 6: small-range BGPS reaches AHEAD x BFG sooner than each of ``rivals`` (names of
    :data:`RIVALS`; medians over trials); ``claim`` overrides the claim's wording."""
    small = [registry.BGPS.column(r) for r in action_ranges if r <= SMALL + 1e-12]
    groups = [("BGPS r<=0.2", small)] + [(name, RIVALS[name]) for name in rivals]
    lines, held, missing, unjudged = [], [], [], []
    for s, t in problems:
        bfg_return = res.bfg_return(s, t)
        if bfg_return is not None and bfg_return <= 0:
            unjudged.append(non_positive_bfg(s, t, bfg_return))
            continue
        medians = {}
        for name, methods in groups:
            curves = [tr.curve() for m in methods for tr in res.trials.get((s, t, m), [])
                      if tr.finished]
            steps = [steps_to_reach(c, AHEAD * bfg_return) for c in curves
                     if c is not None] if bfg_return is not None else []
            if steps:
                medians[name] = float(np.median(steps))
        if bfg_return is None or len(medians) < len(groups):
            missing.append(f"{s}-{t} " + ", ".join(n for n, _ in groups if n not in medians))
            continue
        ok = medians["BGPS r<=0.2"] < min(medians[name] for name in rivals)
        held.append(ok)
        text = ", ".join(f"{n} {'never' if math.isinf(v) else f'{v:,.0f}'}"
                         for n, v in medians.items())
        lines.append(f"{s} Re {t}: median steps to {AHEAD:g} x BFG: {text}: "
                     f"{'faster' if ok else 'not faster'}")
    claim = claim or (f"Small-range BGPS reaches {AHEAD:g} x BFG in fewer steps than "
                      + " and ".join(rivals))
    return conclude(claim, lines, held, missing, unjudged)


def first_harmonic(alpha: np.ndarray, omega: float, dt: float = DT):
    """Least-squares fit of alpha_i(t) = c_i + a_i cos(omega t) + b_i sin(omega t) to a trajectory
    alpha (T, 2): amplitudes (2,), phases (2,) rad, and the share of variance explained."""
    t = np.arange(len(alpha)) * dt
    basis = np.column_stack([np.ones_like(t), np.cos(omega * t), np.sin(omega * t)])
    coef, *_ = np.linalg.lstsq(basis, alpha, rcond=None)
    fit = basis @ coef
    explained = 1 - np.sum((alpha - fit) ** 2) / np.sum((alpha - alpha.mean(axis=0)) ** 2)
    amplitude = np.hypot(coef[1], coef[2])
    phase = np.arctan2(-coef[2], coef[1])  # a cos + b sin = A cos(omega t + phase)
    return amplitude, phase, float(explained)


def figure4(res: Results, cells: list[Cell]) -> Verdict:
    """Claim 7 on the best small-range BGPS run of the low-Re distance problem."""
    claim = "The best low-Re BGPS gait stays close to BFG, with shifted phase and amplitude"
    best = None
    for c in cells:
        if (c.swimmer, c.task) == ("low", "distance") and _small(c.method):
            for tr in res.trials.get(("low", "distance", c.method), []):
                if tr.finished and (best is None or tr.metrics["final_return"]
                                    > best[1].metrics["final_return"]):
                    best = (c.label, tr)
    record = None if best is None else best[1].actions()
    if record is None:
        return Verdict(claim, "cannot be judged",
                       ["no finished small-range BGPS run of the low-Re distance problem"])
    actions = np.asarray(record["actions"], dtype=float)
    alpha = np.vstack([ALPHA0, ALPHA0 + DT * np.cumsum(actions, axis=0)])
    gait = bfg()
    reference = gait(np.arange(len(alpha)) * DT)
    amp, phase, explained = first_harmonic(alpha, gait.omega)
    amp0, phase0, _ = first_harmonic(reference, gait.omega)
    lag, lag0 = _wrap(phase[1] - phase[0]), _wrap(phase0[1] - phase0[0])
    change = max(float(np.max(np.abs(amp / amp0 - 1))), abs(_wrap(lag - lag0)))
    similar, shifted = explained >= SIMILAR, change > SHIFTED
    lines = [f"{best[0]} seed {best[1].seed} (final return {fmt(best[1].metrics['final_return'])}):"
             f" the harmonic at BFG's frequency explains {explained:.0%} of the joint angles' "
             f"variance ({'similar' if similar else 'not similar'}; need {SIMILAR:.0%})",
             f"amplitudes {amp[0]:.3f}, {amp[1]:.3f} rad vs BFG {amp0[0]:.3f}, {amp0[1]:.3f}; "
             f"relative phase {lag:.3f} vs {lag0:.3f} rad: largest change {change:.3f} "
             f"({'shifted' if shifted else 'not shifted'}; need > {SHIFTED})"]
    return Verdict(claim, "reproduced" if similar and shifted else "not reproduced", lines)


def _wrap(angle: float) -> float:
    return float((angle + math.pi) % (2 * math.pi) - math.pi)


def loop_range(gait: FourierGait, horizon: float = DT * EPISODE_STEPS) -> float:
    """Mean over the joints of max - min of alpha, rad: over one period, or over the episode
    (``horizon``, s) when a period is longer than it. The optimiser bounds alpha only where the
    episode plays it, so the rest of a longer period is no part of the gait (it can leave the
    joint limit far behind)."""
    if gait.period > horizon:
        alpha = gait(np.linspace(0, horizon, 2000))
    else:
        alpha = gait(np.linspace(0, gait.period, 2000, endpoint=False))
    return float(np.mean(alpha.max(axis=0) - alpha.min(axis=0)))


def geometric_range(res: Results) -> Verdict:
    """Claim 8 from the Optimal-N gaits."""
    n = res.config.optimise.harmonics
    claim = f"Optimal gaits span a larger range at low Re than at high Re (Optimal-{n})"
    lines, held, missing = [], [], []
    for task in res.config.tasks:
        ranges = {}
        for swimmer in ("low", "high"):
            record = res.fourier.get((swimmer, task, n))
            if record is not None:
                ranges[swimmer] = loop_range(FourierGait.from_dict(record))
        if len(ranges) < 2:
            missing.append(f"{task}: Optimal-{n} of " + " and ".join(
                s for s in ("low", "high") if s not in ranges))
            continue
        ok = ranges["low"] > ranges["high"] + SAME_RANGE
        same = abs(ranges["low"] - ranges["high"]) <= SAME_RANGE
        held.append(ok)
        lines.append(f"{task}: mean joint range low Re {ranges['low']:.3f} rad vs high Re "
                     f"{ranges['high']:.3f} rad: " + ("larger at low Re" if ok else
                     f"the same (within {SAME_RANGE:g} rad)" if same else "not larger"))
    return conclude(claim, lines, held, missing)


def judge_further(res: Results, cells: list[Cell]) -> list[Verdict]:
    """Claims 4-8 (the module docstring), in order."""
    problems, ranges = res.config.problems, res.config.learn.action_ranges
    return [best_among(cells, problems, everyone=False), best_among(cells, problems, everyone=True),
            convergence(res, problems, ranges), speed(res, problems, ranges), figure4(res, cells),
            geometric_range(res)]

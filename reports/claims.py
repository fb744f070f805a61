"""The paper's further claims, judged from the curves, the gaits and the optima, each naming the
numbers it rests on and the probability that it holds when the seeds are resampled (the first
ones, from the table alone, are :mod:`swimbench.reports.verdicts`, which says how a verdict is
read).

4. "For both the low and high Reynolds swimmers, our algorithm produced the best result [...]
   among all the methods we tested": the best small-range BGPS-on-BFG cell's whole interval
   (Holm-corrected for the choice of the best range) lies above the mean of every other cell of
   the row. Judged against the paper's methods (BFG, PPO, phase-DDPG, BGPS at the other ranges).
5. The same against every method here (with Optimal-N, BGPS on Optimal-N and the fair fight's).
6. "Training tends to converge to a higher reward when the action range is between 0.1 and 0.2,
   but fails to converge when between 0.3 and 0.6", which the paper states of figure 3, the
   low-Re distance problem (:data:`FIGURE_PROBLEM`): a run *converged* when its last
   :data:`WINDOW` evaluations vary by at most :data:`STEADY` of their mean (coefficient of
   variation); the claim holds when the small ranges' median last-window return is higher and a
   larger share of their runs converged. It is judged on that problem; the others are reported
   beside it and do not count.
7. Speed: the steps a run needs until its evaluation first closes :data:`GAP_SHARE` of the gap
   from its own first evaluation to the problem's ceiling (the median over seeds; "never" counts
   as more than any finite count). It holds when small-range BGPS gets there in fewer steps than
   PPO and phase-DDPG. A head start cannot satisfy it by itself, unlike the earlier reading, the
   steps to :data:`AHEAD` x BFG's return, which BGPS, starting at BFG, reaches by a 5 % step; that
   reading is printed beside it.
8. Figure 4: the best low-Re BGPS gait is "similar to but improve[s] upon the baseline", with
   "varying of the relative phases and amplitudes". The paper's reading: its figure shows "the best
   learning trial (BGPS 0.15)", so the claim is judged on the best trial (by final return) of the
   BGPS cell at :data:`FIGURE4_RANGE` on :data:`FIGURE_PROBLEM`: the first harmonic at BFG's
   frequency explains at least :data:`SIMILAR` of the joint angles' variance (similar), and its
   amplitudes or relative phase differ from BFG's by more than :data:`SHIFTED` (shifted). The
   measure's spread over every small-range trial of that problem is printed beside it.
9. The geometric claim that the optimal gaits span "a larger range for the low Reynolds case and a
   smaller range for the high Reynolds case": the Optimal-N loops' joint ranges (max - min of each
   joint over a period, or over the episode for a period longer than it; averaged over the two
   joints), low Re against high Re, per task. Where both optima press against the joint limit
   (the optimiser's record of active constraints), both ranges are set by the joint box, not by
   the fluid: that task is *not judged* ("decided by the joint box"), with the ranges printed.
"""

from __future__ import annotations

import math

import numpy as np

from swimbench import methods as registry
from swimbench.gaits import FourierGait, bfg
from swimbench.protocol import ALPHA0, DT, EPISODE_STEPS
from swimbench.reports.results import Results
from swimbench.reports.table import Cell, fmt
from swimbench.reports.verdicts import (SMALL, Check, Draws, Verdict, best_of, conclude, holm_note,
                                        mean, non_positive_bfg, read, unjudgeable)

WINDOW = 10  #: evaluations at the end of a curve that show whether it converged
STEADY = 0.05  #: a converged run's last evaluations vary by at most this fraction of their mean
GAP_SHARE = 0.5  #: the speed claim's target: this share of the gap from a run's start to the ceiling
AHEAD = 1.05  #: the earlier speed reading's target: this multiple of BFG's return
SIMILAR = 0.8  #: share of the joint angles' variance the BFG-frequency harmonic must explain
SHIFTED = 0.05  #: relative amplitude change, or phase change in rad, that counts as shifted
#: rad: two loops' mean joint ranges closer than this are the same (two gaits that both sweep the
#: joint limit's whole range differ by the optimiser's shrink into the bounds, about 1e-4 rad)
SAME_RANGE = 1e-3
#: the problem of the paper's figures 3 and 4 (low Re, distance), where it states claims 6 and 8
FIGURE_PROBLEM = ("low", "distance")
#: rad/s: the action range of the trial the paper's figure 4 shows ("BGPS 0.15")
FIGURE4_RANGE = 0.15


def _small(method: str) -> bool:
    base, _, r = method.partition(":")
    return base == registry.BGPS.id and r != "" and float(r) <= SMALL + 1e-12


def _large(method: str) -> bool:
    base, _, r = method.partition(":")
    return base == registry.BGPS.id and r != "" and float(r) > SMALL + 1e-12


def _row(cells: list[Cell], s: str, t: str) -> list[Cell]:
    return [c for c in cells if (c.swimmer, c.task) == (s, t) and c.mean is not None]


def best_among(cells: list[Cell], problems, everyone: bool, draws: Draws | None = None,
               key: str = "") -> Verdict:
    """Claims 4 and 5: the best small-range BGPS-on-BFG cell (Holm-corrected) above every other
    cell's mean."""
    draws = draws or Draws()
    paper = {m.id for m in registry.all_methods() if m.paper}
    checks, missing = [], []
    for s, t in problems:
        row = [c for c in _row(cells, s, t) if everyone or c.method.split(":")[0] in paper]
        small = [c for c in row if _small(c.method)]
        others = [c for c in row if not _small(c.method)]
        if not small or not others:
            missing.append(f"{s}-{t} " + ("BGPS r<=0.2" if not small else "other methods"))
            continue
        _, lows = best_of(draws, small)
        rivals = np.max([mean(draws.of(c)) for c in others], axis=0)
        holds = lows > rivals
        best = max(small, key=lambda c: c.mean)
        rival = max(others, key=lambda c: c.mean)
        checks.append(Check(f"{s}-{t}", f"{s} Re {t}: {best.label} {fmt(best.mean)}"
                            f"{holm_note(small)} vs best other {rival.label} {fmt(rival.mean)}: "
                            f"{'best' if holds[0] else 'not best'}", holds,
                            read(*small, *others)))
    scope = "every method here, with Optimal-N and BGPS-opt" if everyone else "the paper's methods"
    return conclude(f"BGPS with a small range is the best among {scope}", checks, missing,
                    key=key)


def _last_window(curve) -> np.ndarray | None:
    if curve is None or len(curve["return"]) < WINDOW:
        return None
    return curve["return"][-WINDOW:]


def _finished(res: Results, s: str, t: str, method: str) -> list:
    """The cell's finished trials, in the order of its values (:meth:`Results.scores`)."""
    return [tr for tr in res.trials.get((s, t, method), []) if tr.finished]


def _cells_read(res: Results, s: str, t: str, methods: list[str]) -> tuple:
    """(swimmer, task, method) of those of ``methods`` with finished trials on (s, t): the cells
    :func:`_per_trial` resamples."""
    return tuple((s, t, m) for m in methods if _finished(res, s, t, m))


def _per_trial(res: Results, draws: Draws, s: str, t: str, methods: list[str], measure):
    """``measure(trial)`` (a float, NaN where it cannot be measured) of every finished trial of
    each of ``methods``, resampled by the cells' draws and pooled: (rows, trials in all)."""
    pooled = []
    for m in methods:
        trials = _finished(res, s, t, m)
        if trials:
            values = np.array([measure(tr) for tr in trials], dtype=float)
            pooled.append(values[draws.picks((s, t, m), len(trials))])
    return np.hstack(pooled) if pooled else np.empty((draws.rows(), 0))


def convergence(res: Results, problems, action_ranges, draws: Draws | None = None,
                key: str = "6") -> Verdict:
    """Claim 6 from the curves of BGPS on BFG, on :data:`FIGURE_PROBLEM`; the other problems'
    readings are printed beside it and do not count."""
    draws = draws or Draws()
    small = [registry.BGPS.column(r) for r in action_ranges if r <= SMALL + 1e-12]
    large = [registry.BGPS.column(r) for r in action_ranges if r > SMALL + 1e-12]
    claim = ("Small ranges converge higher; large ranges fail to converge (from the curves, "
             "low Re distance)")
    if not small or not large:
        return unjudgeable(claim, "needs ranges both <= 0.2 and >= 0.3", key)

    def level(tr):
        w = _last_window(tr.curve())
        return np.nan if w is None else float(w.mean())

    def steady(tr):
        w = _last_window(tr.curve())
        return np.nan if w is None else float(w.std() <= STEADY * abs(w.mean()))

    checks, notes, missing = [], [], []
    for s, t in problems:
        levels = [_per_trial(res, draws, s, t, g, level) for g in (small, large)]
        steadies = [_per_trial(res, draws, s, t, g, steady) for g in (small, large)]
        if any(np.isnan(x[0]).all() for x in levels):
            if (s, t) == FIGURE_PROBLEM:
                missing.append(f"{s}-{t} BGPS curves of {WINDOW}+ evaluations at "
                               + ("r<=0.2" if np.isnan(levels[0][0]).all() else "r>=0.3"))
            continue
        with np.errstate(all="ignore"):
            med = [np.nanmedian(x, axis=1) for x in levels]
            share = [np.nanmean(x, axis=1) for x in steadies]
        holds = (med[0] > med[1]) & (share[0] > share[1])
        line = (f"{s} Re {t}: last-{WINDOW} median r<=0.2 {fmt(med[0][0])} vs r>=0.3 "
                f"{fmt(med[1][0])}; converged {share[0][0]:.0%} vs {share[1][0]:.0%}: "
                f"{'as claimed' if holds[0] else 'not as claimed'}")
        if (s, t) == FIGURE_PROBLEM:
            checks.append(Check(f"{s}-{t}", line, holds, _cells_read(res, s, t, small + large)))
        else:
            notes.append(f"(not part of the claim) {line}")
    if FIGURE_PROBLEM not in problems:
        missing.append(f"{'-'.join(FIGURE_PROBLEM)} (the problem the paper states it for)")
    return conclude(claim, checks, missing, key=key, notes=notes)


def steps_to_reach(curve, target: float) -> float:
    """The first evaluation's step count at which the return reaches ``target`` (inf: never)."""
    hits = np.flatnonzero(curve["return"] >= target)
    return float(curve["steps"][hits[0]]) if hits.size else math.inf


def steps_to_close(curve, ceiling: float, share: float = GAP_SHARE) -> float:
    """Steps until the return first closes ``share`` of the gap from the run's first evaluation
    to ``ceiling`` (inf: never; 0 for a run that starts at or above it)."""
    first = float(curve["return"][0])
    return steps_to_reach(curve, first + share * (ceiling - first))


#: The learners from scratch that small-range BGPS races in :func:`speed`, by name.
RIVALS = {"PPO": [registry.PPO.id], "phase-DDPG": [registry.PHASE_DDPG.id]}


def speed(res: Results, problems, action_ranges, rivals=("PPO", "phase-DDPG"),
          claim: str | None = None, draws: Draws | None = None, key: str = "7") -> Verdict:
    """Claim 7: small-range BGPS closes GAP_SHARE of its gap to the ceiling sooner than each of
    ``rivals`` (names of :data:`RIVALS`; medians over trials), with the earlier reading (steps to
    AHEAD x BFG) beside it; ``claim`` overrides the claim's wording."""
    draws = draws or Draws()
    small = [registry.BGPS.column(r) for r in action_ranges if r <= SMALL + 1e-12]
    groups = [("BGPS r<=0.2", small)] + [(name, RIVALS[name]) for name in rivals]
    checks, missing, unjudged = [], [], []
    for s, t in problems:
        bfg_return, ceiling = res.bfg_return(s, t), res.ceiling_return(s, t)
        if bfg_return is not None and bfg_return <= 0:
            unjudged.append(non_positive_bfg(s, t, bfg_return))
            continue
        if ceiling is None or bfg_return is None:
            missing.append(f"{s}-{t} " + ("ceiling" if ceiling is None else "BFG"))
            continue

        def closing(tr, ceiling=ceiling):
            curve = tr.curve()
            return math.nan if curve is None else steps_to_close(curve, ceiling)

        def reaching(tr, target=AHEAD * bfg_return):
            curve = tr.curve()
            return math.nan if curve is None else steps_to_reach(curve, target)

        steps = {n: _per_trial(res, draws, s, t, ms, closing) for n, ms in groups}
        absent = [n for n, x in steps.items() if np.isnan(x[0]).all()]
        if absent:
            missing.append(f"{s}-{t} " + ", ".join(absent))
            continue
        medians = {n: np.nanmedian(x, axis=1) for n, x in steps.items()}
        holds = medians["BGPS r<=0.2"] < np.min([medians[n] for n in rivals], axis=0)
        earlier = {n: float(np.nanmedian(_per_trial(res, draws, s, t, ms, reaching)[0]))
                   for n, ms in groups}
        checks.append(Check(
            f"{s}-{t}",
            f"{s} Re {t}: median steps to close {GAP_SHARE:.0%} of the gap to the ceiling: "
            f"{_steps(medians, 0)}: {'faster' if holds[0] else 'not faster'} (the earlier reading,"
            f" steps to {AHEAD:g} x BFG: {_steps(earlier)})", holds,
            _cells_read(res, s, t, [m for _, ms in groups for m in ms])))
    claim = claim or (f"Small-range BGPS closes {GAP_SHARE:.0%} of its gap to the ceiling in "
                      "fewer steps than " + " and ".join(rivals))
    return conclude(claim, checks, missing, unjudged, key=key)


def _steps(medians: dict, row: int | None = None) -> str:
    values = {n: (float(v[row]) if row is not None else v) for n, v in medians.items()}
    return ", ".join(f"{n} {'never' if math.isinf(v) else f'{v:,.0f}'}" for n, v in values.items())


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


def gait_measure(record: dict) -> tuple[float, float, np.ndarray, float, float]:
    """Figure 4's measure of one run's recorded episode (``actions.json``): the share of the
    joint angles' variance its harmonic at BFG's frequency explains, the largest relative change
    of amplitude or of relative phase (rad) against BFG's, its amplitudes (2,), its relative
    phase and BFG's."""
    actions = np.asarray(record["actions"], dtype=float)
    alpha = np.vstack([ALPHA0, ALPHA0 + DT * np.cumsum(actions, axis=0)])
    gait = bfg()
    reference = gait(np.arange(len(alpha)) * DT)
    amp, phase, explained = first_harmonic(alpha, gait.omega)
    amp0, phase0, _ = first_harmonic(reference, gait.omega)
    lag, lag0 = _wrap(phase[1] - phase[0]), _wrap(phase0[1] - phase0[0])
    change = max(float(np.max(np.abs(amp / amp0 - 1))), abs(_wrap(lag - lag0)))
    return explained, change, amp, lag, lag0


def figure4(res: Results, cells: list[Cell], draws: Draws | None = None,
            key: str = "8") -> Verdict:
    """Claim 8 on the paper's reading: the best trial of BGPS at FIGURE4_RANGE on
    FIGURE_PROBLEM, resampled over that cell's seeds; the measure's spread over every
    small-range trial of the problem beside it."""
    draws = draws or Draws()
    claim = "The best low-Re BGPS gait stays close to BFG, with shifted phase and amplitude"
    s, t = FIGURE_PROBLEM
    method = registry.BGPS.column(FIGURE4_RANGE)
    trials = _finished(res, s, t, method)
    measured = [(tr, gait_measure(rec)) for tr in trials if (rec := tr.actions()) is not None]
    if not measured or len(measured) < len(trials):
        return unjudgeable(claim, f"needs the recorded episodes of the finished "
                                  f"{registry.label(method)} trials of {s}-Re {t}", key)
    final = np.array([tr.metrics["final_return"] for tr, _ in measured])
    ok = np.array([m[0] >= SIMILAR and m[1] > SHIFTED for _, m in measured])
    picks = draws.picks((s, t, method), len(measured))
    best_index = picks[np.arange(picks.shape[0]), final[picks].argmax(axis=1)]
    holds = ok[best_index]
    best, (explained, change, amp, lag, lag0) = measured[int(final.argmax())]
    amp0 = first_harmonic(bfg()(np.arange(EPISODE_STEPS + 1) * DT), bfg().omega)[0]
    line = (f"{registry.label(method)} seed {best.seed}, its best trial (final return "
            f"{fmt(best.metrics['final_return'])}): the harmonic at BFG's frequency explains "
            f"{explained:.1%} of the joint angles' variance "
            f"({'similar' if explained >= SIMILAR else 'not similar'}; need {SIMILAR:.0%}); "
            f"amplitudes {amp[0]:.3f}, {amp[1]:.3f} rad vs BFG "
            f"{amp0[0]:.3f}, {amp0[1]:.3f}; relative phase {lag:.3f} vs {lag0:.3f} rad: largest "
            f"change {change:.3f} ({'shifted' if change > SHIFTED else 'not shifted'}; need > "
            f"{SHIFTED})")
    spread = [gait_measure(rec)[0] for c in cells if (c.swimmer, c.task) == FIGURE_PROBLEM
              and _small(c.method) for tr in _finished(res, s, t, c.method)
              if (rec := tr.actions()) is not None]
    notes = [f"the measure over every small-range BGPS trial of {s}-Re {t} ({len(spread)} "
             f"trials): explained share median {np.median(spread):.1%}, from {min(spread):.1%} "
             f"to {max(spread):.1%}; {np.mean(np.array(spread) >= SIMILAR):.0%} of them "
             "similar"] if spread else []
    return conclude(claim, [Check(f"{s}-{t}", line, holds, ((s, t, method),))], [], key=key,
                    notes=notes)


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


def on_the_box(record: dict) -> bool | None:
    """Whether an optimum presses against the joint limit (the optimiser's record of active
    constraints); None where the record does not say."""
    active = (record.get("active_constraints") or {}).get("joint_limit")
    return None if active is None else active["samples"] > 0


def geometric_range(res: Results, key: str = "9") -> Verdict:
    """Claim 9 from the Optimal-N gaits; a task where both optima press against the joint box is
    not judged."""
    n = res.config.optimise.harmonics
    claim = f"Optimal gaits span a larger range at low Re than at high Re (Optimal-{n})"
    checks, missing, unjudged = [], [], []
    for task in res.config.tasks:
        ranges, boxed = {}, {}
        for swimmer in ("low", "high"):
            record = res.fourier.get((swimmer, task, n))
            if record is not None:
                ranges[swimmer] = loop_range(FourierGait.from_dict(record))
                boxed[swimmer] = on_the_box(record)
        if len(ranges) < 2:
            missing.append(f"{task}: Optimal-{n} of " + " and ".join(
                s for s in ("low", "high") if s not in ranges))
            continue
        measured = (f"{task}: mean joint range low Re {ranges['low']:.3f} rad vs high Re "
                    f"{ranges['high']:.3f} rad")
        if boxed["low"] and boxed["high"]:
            unjudged.append(f"{measured}, both optima on the joint limit: decided by the joint "
                            "box, not by the fluid")
            continue
        ok = ranges["low"] > ranges["high"] + SAME_RANGE
        same = abs(ranges["low"] - ranges["high"]) <= SAME_RANGE
        checks.append(Check(task, measured + ": " + (
            "larger at low Re" if ok else f"the same (within {SAME_RANGE:g} rad)" if same
            else "not larger"), np.array([ok])))
    return conclude(claim, checks, missing, unjudged, key=key)


def judge_further(res: Results, cells: list[Cell]) -> list[Verdict]:
    """Claims 4-9 (the module docstring), in order."""
    problems, ranges = res.config.problems, res.config.learn.action_ranges
    draws = Draws()
    return [best_among(cells, problems, everyone=False, draws=draws, key="4"),
            best_among(cells, problems, everyone=True, draws=draws, key="5"),
            convergence(res, problems, ranges, draws), speed(res, problems, ranges, draws=draws),
            figure4(res, cells, draws), geometric_range(res)]

"""The fair fight: the paper's conclusion judged against learners the paper did not try.

The paper concludes that RL from scratch "performs extremely poorly" and that guiding it with a
baseline gait (BGPS) does much better. Its PPO ran at the PPO paper's defaults. The fair fight adds
the library learners at the RL Zoo's tuned Swimmer settings (the registry's ``library`` methods:
PPO-tuned, SAC, TD3 and the others from scratch, and BGPS-tuned: BGPS on the tuned PPO), and asks
whether the conclusion survives them, numbered after the verdict pages' claims 1-9:

10. Tuned learners from scratch perform extremely poorly too: every from-scratch library learner
    the config ran (:func:`scratch_learners`) has its whole 95 % interval at or below
    :data:`~swimbench.reports.verdicts.POOR` x BFG's return, as claim 2 judges the paper's PPO
    and phase-DDPG (the ratio to BFG is printed).
11. The paper's guided learner beats the tuned ones from scratch: the best small-range (r <= 0.2)
    BGPS-on-BFG cell, at the paper's settings, has its whole interval above the mean of the best
    from-scratch library learner, as claim 4 judges a rival.
12. Guidance also helps the tuned learner: the best small-range BGPS-tuned cell has its whole
    interval above PPO-tuned's whole interval (the two intervals do not overlap).

A problem is judged when its cells have run; missing ones are named (``not run``). Without any
library learner in the config there is nothing to judge and no verdict.
"""

from __future__ import annotations

from swimbench import methods as registry
from swimbench.reports.table import Cell, fmt, fmt_pm
from swimbench.reports.verdicts import (POOR, SMALL, Verdict, conclude, interval,
                                        non_positive_bfg)



def scratch_learners(methods) -> list[str]:
    """Of ``methods``, the library learners that learn from scratch (the registry's ``library``
    and ``scratch``: PPO-tuned, SAC, TD3, TRPO, ARS, ...), in report order."""
    return [m for m in registry.ids(library=True, scratch=True) if m in methods]


def _small(cells: dict, s: str, t: str, family: str, ranges) -> list[Cell]:
    found = [cells.get((s, t, registry.get(family).column(r))) for r in ranges
             if r <= SMALL + 1e-12]
    return [c for c in found if c is not None and c.mean is not None]


def judge_fair_fight(cells: list[Cell], problems, methods, action_ranges) -> list[Verdict]:
    """Claims 10-12 (the module docstring) for the library learners in ``methods`` (the config's
    methods); [] when there are none."""
    scratch = scratch_learners(methods)
    if not any(registry.get(m).library for m in methods):
        return []
    by = {(c.swimmer, c.task, c.method): c for c in cells}
    run = {key: c for key, c in by.items() if c.mean is not None}
    verdicts = []
    names = ", ".join(registry.label(m) for m in scratch)

    # 10. the tuned learners from scratch perform extremely poorly too
    lines, held, missing, unjudged = [], [], [], []
    for s, t in problems if scratch else ():
        bfg = run.get((s, t, registry.BFG.id))
        absent = [m for m in (registry.BFG.id, *scratch) if (s, t, m) not in run]
        if absent:
            missing += [f"{s}-{t} {m}" for m in absent]
            continue
        if bfg.mean <= 0:
            unjudged.append(non_positive_bfg(s, t, bfg.mean))
            continue
        learners = [run[s, t, m] for m in scratch]
        ok = all(interval(c)[1] <= POOR * bfg.mean for c in learners)
        held.append(ok)
        parts = ", ".join(f"{c.label} {fmt_pm(c)} ({c.mean / bfg.mean:.2f} x)" for c in learners)
        lines.append(f"{s} Re {t}: {parts} vs BFG {fmt(bfg.mean)}: "
                     f"{'all at most half' if ok else 'not all at most half'}")
    claim = f"Tuned learners from scratch ({names}) perform extremely poorly too (at most half " \
            "of BFG)"
    verdicts.append(conclude(claim, lines, held, missing, unjudged) if scratch else
                    Verdict("Tuned learners from scratch perform extremely poorly too",
                            "cannot be judged", ["no from-scratch library learner in the config"]))

    # 11. the paper's small-range BGPS beats the best tuned learner from scratch
    lines, held, missing = [], [], []
    for s, t in problems if scratch else ():
        small = _small(run, s, t, registry.BGPS.id, action_ranges)
        absent = ([] if small else ["BGPS r<=0.2"]) + [m for m in scratch if (s, t, m) not in run]
        if absent:
            missing += [f"{s}-{t} {m}" for m in absent]
            continue
        best = max(small, key=lambda c: c.mean)
        rival = max((run[s, t, m] for m in scratch), key=lambda c: c.mean)
        ok = interval(best)[0] > rival.mean
        held.append(ok)
        lines.append(f"{s} Re {t}: {best.label} {fmt_pm(best)} vs best from scratch {rival.label} "
                     f"{fmt_pm(rival)}: {'above' if ok else 'not above'}")
    claim = "BGPS (the paper's settings, r <= 0.2) beats the tuned learners from scratch"
    verdicts.append(conclude(claim, lines, held, missing) if scratch else
                    Verdict(claim, "cannot be judged",
                            ["no from-scratch library learner in the config"]))

    # 12. guidance helps the tuned PPO too
    lines, held, missing = [], [], []
    judged = registry.BGPS_TUNED.id in methods and registry.PPO_TUNED.id in methods
    for s, t in problems if judged else ():
        small = _small(run, s, t, registry.BGPS_TUNED.id, action_ranges)
        rival = run.get((s, t, registry.PPO_TUNED.id))
        absent = (([] if small else [f"{registry.BGPS_TUNED.id} r<=0.2"])
                  + ([] if rival else [registry.PPO_TUNED.id]))
        if absent:
            missing += [f"{s}-{t} {m}" for m in absent]
            continue
        best = max(small, key=lambda c: c.mean)
        ok = interval(best)[0] > interval(rival)[1]
        held.append(ok)
        lines.append(f"{s} Re {t}: {best.label} {fmt_pm(best)} vs {rival.label} {fmt_pm(rival)}: "
                     f"{'above, no overlap' if ok else 'intervals overlap or below'}")
    claim = "Guidance helps the tuned PPO too: BGPS-tuned (r <= 0.2) above PPO-tuned"
    verdicts.append(conclude(claim, lines, held, missing) if judged else
                    Verdict(claim, "cannot be judged",
                            ["needs both ppo-tuned and bgps-tuned in the config"]))
    return verdicts

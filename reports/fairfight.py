"""The fair fight: the paper's conclusion judged against learners the paper did not try.

The paper concludes that RL from scratch "performs extremely poorly" and that guiding it with a
baseline gait (BGPS) does much better. Its PPO ran at the PPO paper's defaults. The fair fight adds
the library learners at the RL Zoo's tuned Swimmer settings (the registry's ``library`` methods:
PPO-tuned, SAC, TD3 and the others from scratch, and BGPS-tuned: BGPS on the tuned PPO), and asks
whether the conclusion survives them, numbered after the verdict pages' claims 1-9:

10. Tuned learners from scratch perform extremely poorly too: every from-scratch library learner
    the config ran (:func:`scratch_learners`) has its whole 95 % interval at or below
    :data:`~swimbench.reports.verdicts.POOR` x BFG's return, as claims 2a and 2b judge the
    paper's PPO and phase-DDPG (the ratio to BFG is printed).
11. The paper's guided learner beats the tuned ones from scratch: the best small-range (r <= 0.2)
    BGPS-on-BFG cell, at the paper's settings, has its whole interval (Holm-corrected for the
    choice of the range) above the mean of the best from-scratch library learner, as claim 4
    judges a rival.
12. Guidance also helps the tuned learner: the best small-range BGPS-tuned cell has its whole
    interval (Holm-corrected) above PPO-tuned's whole interval (the two intervals do not overlap).

Each is read with its probability under resampled seeds (:mod:`swimbench.reports.verdicts`).

A problem is judged when its cells have run; missing ones are named (``not run``). Without any
library learner in the config there is nothing to judge and no verdict.
"""

from __future__ import annotations

import numpy as np

from swimbench import methods as registry
from swimbench.reports.table import Cell, fmt, fmt_pm
from swimbench.reports.verdicts import (SMALL, Check, Draws, Verdict, best_of, conclude, high,
                                        holm_note, mean, poor, read, unjudgeable)



def scratch_learners(methods) -> list[str]:
    """Of ``methods``, the library learners that learn from scratch (the registry's ``library``
    and ``scratch``: PPO-tuned, SAC, TD3, TRPO, ARS, ...), in report order."""
    return [m for m in registry.ids(library=True, scratch=True) if m in methods]


def _small(cells: dict, s: str, t: str, family: str, ranges) -> list[Cell]:
    found = [cells.get((s, t, registry.get(family).column(r))) for r in ranges
             if r <= SMALL + 1e-12]
    return [c for c in found if c is not None and c.mean is not None]


def judge_fair_fight(cells: list[Cell], problems, methods, action_ranges,
                     draws: Draws | None = None) -> list[Verdict]:
    """Claims 10-12 (the module docstring) for the library learners in ``methods`` (the config's
    methods); [] when there are none."""
    scratch = scratch_learners(methods)
    if not any(registry.get(m).library for m in methods):
        return []
    draws = draws or Draws()
    by = {(c.swimmer, c.task, c.method): c for c in cells}
    run = {key: c for key, c in by.items() if c.mean is not None}
    verdicts = []
    names = ", ".join(registry.label(m) for m in scratch)

    # 10. the tuned learners from scratch perform extremely poorly too
    claim = f"Tuned learners from scratch ({names}) perform extremely poorly too (at most half " \
            "of BFG)"
    verdicts.append(poor(run, draws, problems, scratch, names, "10", claim) if scratch else
                    unjudgeable("Tuned learners from scratch perform extremely poorly too",
                                "no from-scratch library learner in the config", "10"))

    # 11. the paper's small-range BGPS beats the best tuned learner from scratch
    claim = "BGPS (the paper's settings, r <= 0.2) beats the tuned learners from scratch"
    checks, missing = [], []
    for s, t in problems if scratch else ():
        small = _small(run, s, t, registry.BGPS.id, action_ranges)
        absent = ([] if small else ["BGPS r<=0.2"]) + [m for m in scratch if (s, t, m) not in run]
        if absent:
            missing += [f"{s}-{t} {m}" for m in absent]
            continue
        _, lows = best_of(draws, small)
        rivals = np.max([mean(draws.of(run[s, t, m])) for m in scratch], axis=0)
        holds = lows > rivals
        best = max(small, key=lambda c: c.mean)
        rival = max((run[s, t, m] for m in scratch), key=lambda c: c.mean)
        checks.append(Check(f"{s}-{t}", f"{s} Re {t}: {best.label} {fmt_pm(best)}"
                            f"{holm_note(small)} vs best from scratch {rival.label} "
                            f"{fmt_pm(rival)}: {'above' if holds[0] else 'not above'}", holds,
                            read(*small, *(run[s, t, m] for m in scratch))))
    verdicts.append(conclude(claim, checks, missing, key="11") if scratch else
                    unjudgeable(claim, "no from-scratch library learner in the config", "11"))

    # 12. guidance helps the tuned PPO too
    claim = "Guidance helps the tuned PPO too: BGPS-tuned (r <= 0.2) above PPO-tuned"
    checks, missing = [], []
    judged = registry.BGPS_TUNED.id in methods and registry.PPO_TUNED.id in methods
    for s, t in problems if judged else ():
        small = _small(run, s, t, registry.BGPS_TUNED.id, action_ranges)
        rival = run.get((s, t, registry.PPO_TUNED.id))
        absent = (([] if small else [f"{registry.BGPS_TUNED.id} r<=0.2"])
                  + ([] if rival else [registry.PPO_TUNED.id]))
        if absent:
            missing += [f"{s}-{t} {m}" for m in absent]
            continue
        _, lows = best_of(draws, small)
        holds = lows > high(draws.of(rival))
        best = max(small, key=lambda c: c.mean)
        checks.append(Check(f"{s}-{t}", f"{s} Re {t}: {best.label} {fmt_pm(best)}"
                            f"{holm_note(small)} vs {rival.label} {fmt_pm(rival)}: "
                            f"{'above, no overlap' if holds[0] else 'intervals overlap or below'}",
                            holds, read(*small, rival)))
    verdicts.append(conclude(claim, checks, missing, key="12") if judged else
                    unjudgeable(claim, "needs both ppo-tuned and bgps-tuned in the config", "12"))
    return verdicts

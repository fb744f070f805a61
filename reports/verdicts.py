"""The paper's claims, each judged on our runs.

1. BGPS with a small action range beats BFG. Small means r <= 0.2, the ranges of the paper's best
   cells. In a problem it holds when the best small-range BGPS-on-BFG cell has its whole 95 %
   interval above the BFG return.
2. PPO and phase-DDPG, learning from scratch, "perform extremely poorly ... unable to learn a gait
   that performs even close to the baseline": judged strictly as both cells' whole 95 % intervals
   at or below half the BFG return (the ratio to BFG is printed).
3. A smaller action range helps: the BGPS-on-BFG returns at r <= 0.2 exceed those at r >= 0.3, with
   a 95 % bootstrap interval of the difference of means above 0.

A claim is *reproduced* when it holds in every problem (swimmer x task) of the grid, and *not
reproduced* as soon as it fails in one, with the problems where it holds counted. A cell with one
seed has no interval; its mean is used and the verdict says so. A claim that holds wherever it
could be judged, but needs cells nobody ran, *cannot be judged* and names the missing cells.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swimbench import methods as registry
from swimbench.io import atomic_write_text
from swimbench.reports.markdown import robustness_markdown, verdicts_markdown
from swimbench.reports.table import Cell, fmt, fmt_pm

SMALL = 0.2  #: rad/s: action ranges at or below this count as small
POOR = 0.5  #: "extremely poorly": at most this fraction of BFG's return


@dataclass
class Verdict:
    claim: str
    status: str                        # "reproduced", "not reproduced", "cannot be judged"
    lines: list[str] = field(default_factory=list)  # the evidence, one line per problem
    #: (problems where it holds, problems judged), for a claim judged problem by problem
    held: tuple[int, int] | None = None


def interval(c: Cell) -> tuple[float, float]:
    half = c.ci95 or 0.0
    return c.mean - half, c.mean + half


def _seeds_note(*cells: Cell) -> str:
    return " (one seed: no interval)" if any(c.ci95 is None and c.planned > 1 for c in cells) \
        else ""


def conclude(claim: str, lines: list[str], held: list[bool], missing: list[str],
             unjudged: list[str] = ()) -> Verdict:
    """Reproduced if it holds in every problem; not reproduced as soon as one judged problem
    fails; otherwise (it holds wherever it could be judged, but cells are missing, or
    ``unjudged`` problems have no meaningful test) undecided."""
    if missing:
        lines.append(f"not run: {', '.join(sorted(set(missing)))}")
    if unjudged:
        lines.append(f"not judged: {'; '.join(unjudged)}")
    lines.append(f"holds in {sum(held)} of {len(held)} problems judged")
    count = (int(sum(held)), len(held))  # plain ints: held may be NumPy booleans
    if not all(held):
        return Verdict(claim, "not reproduced", lines, count)
    return Verdict(claim, "cannot be judged" if missing or unjudged or not held else
                   "reproduced", lines, count)


def non_positive_bfg(swimmer: str, task: str, bfg_return: float) -> str:
    """Why a claim stated as a multiple of BFG's return is not judged where that return is not
    positive (a protocol variant can make it so: a multiple of it then means nothing)."""
    return f"{swimmer}-{task}: BFG's return {fmt(bfg_return)} is not positive"


def judge(cells: list[Cell], problems, action_ranges, seed: int = 0) -> list[Verdict]:
    by = {(c.swimmer, c.task, c.method): c for c in cells}
    small = [r for r in action_ranges if r <= SMALL + 1e-12]
    large = [r for r in action_ranges if r > SMALL + 1e-12]
    verdicts = []

    # 1. small-range BGPS beats BFG
    lines, held, missing = [], [], []
    for s, t in problems:
        bfg = by.get((s, t, registry.BFG.id))
        cands = [by.get((s, t, registry.BGPS.column(r))) for r in small]
        run = [c for c in cands if c is not None and c.mean is not None]
        if bfg is None or bfg.mean is None or not run:
            missing += [f"{s}-{t} " + ("BFG" if bfg is None or bfg.mean is None
                                       else "BGPS r<=0.2")]
            continue
        best = max(run, key=lambda c: c.mean)
        ok = interval(best)[0] > bfg.mean
        held.append(ok)
        lines.append(f"{s} Re {t}: best small range {best.label} {fmt_pm(best)} vs BFG "
                     f"{fmt(bfg.mean)}: {'above' if ok else 'not above'}{_seeds_note(best)}")
    claim = "BGPS with a small action range (r <= 0.2) beats BFG"
    verdicts.append(conclude(claim, lines, held, missing) if small else
                    Verdict(claim, "cannot be judged", ["no action range <= 0.2 in the config"]))

    # 2. PPO and phase-DDPG from scratch perform extremely poorly: at most half of BFG
    lines, held, missing, unjudged = [], [], [], []
    for s, t in problems:
        bfg = by.get((s, t, registry.BFG.id))
        scratch = [by.get((s, t, m)) for m in (registry.PPO.id, registry.PHASE_DDPG.id)]
        absent = [m for m, c in zip(("PPO", "phase-DDPG"), scratch) if c is None or c.mean is None]
        if bfg is None or bfg.mean is None or absent:
            missing += [f"{s}-{t} {m}" for m in (absent or ["BFG"])]
            continue
        if bfg.mean <= 0:
            unjudged.append(non_positive_bfg(s, t, bfg.mean))
            continue
        ok = all(interval(c)[1] <= POOR * bfg.mean for c in scratch)
        held.append(ok)
        parts = ", ".join(f"{c.label} {fmt_pm(c)} ({c.mean / bfg.mean:.2f} x)"
                          for c in scratch)
        lines.append(f"{s} Re {t}: {parts} vs BFG {fmt(bfg.mean)}: "
                     f"{'both at most half' if ok else 'not both at most half'}"
                     f"{_seeds_note(*scratch)}")
    verdicts.append(conclude("PPO and phase-DDPG from scratch perform extremely poorly (at most "
                              "half of BFG)", lines, held, missing, unjudged))

    # 3. a smaller action range helps
    lines, held, missing = [], [], []
    rng = np.random.default_rng(seed)
    for s, t in problems if small and large else ():
        groups = []
        for rs in (small, large):
            keys = [(s, t, registry.BGPS.column(r)) for r in rs]
            groups.append(np.array([v for k in keys if k in by for v in by[k].values]))
        if any(g.size == 0 for g in groups):
            missing.append(f"{s}-{t} BGPS " + ("r<=0.2" if groups[0].size == 0 else "r>=0.3"))
            continue
        a, b = groups
        boot = (rng.choice(a, (2000, a.size)).mean(1) - rng.choice(b, (2000, b.size)).mean(1))
        low = np.percentile(boot, 2.5)
        ok = low > 0
        held.append(ok)
        lines.append(f"{s} Re {t}: mean at r<=0.2 {fmt(a.mean())} vs r>=0.3 {fmt(b.mean())}; "
                     f"difference {fmt(a.mean() - b.mean())}, 95% CI lower end {fmt(low)}: "
                     f"{'helps' if ok else 'not shown'}")
    claim = "A smaller action range helps (BGPS on BFG, r <= 0.2 against r >= 0.3)"
    verdicts.append(conclude(claim, lines, held, missing) if small and large else
                    Verdict(claim, "cannot be judged",
                            ["needs action ranges both <= 0.2 and >= 0.3 in the config"]))
    return verdicts


def write_verdicts(verdicts: list[Verdict], path, title: str,
                   robustness: tuple[str, list[list[str]]] | None = None) -> None:
    """The verdicts as Markdown (numbered as on the report's pages, each with its evidence), for
    the README and for reading beside the PDF; with ``robustness`` (the robustness verdict page's
    summary and its per-problem-and-perturbation lines,
    :func:`swimbench.reports.report.robustness_verdicts`) a section for it follows."""
    text = [f"# {title}", "", verdicts_markdown(verdicts)]
    if robustness is not None:
        text += ["## Robustness: where closed loop overtakes open loop", "",
                 robustness_markdown(robustness)]
    atomic_write_text(path, "\n".join(text))

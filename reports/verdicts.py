"""The paper's claims, each judged on our runs, problem by problem, with the probability that the
verdict holds when the seeds are resampled.

1. BGPS with a small action range beats BFG. Small means r <= 0.2, the ranges of the paper's best
   cells. In a problem it holds when the best small-range BGPS-on-BFG cell has its whole
   interval above the BFG return; the interval is Holm-corrected for the choice of the best of
   the small ranges (:func:`holm_confidence`).
2a. PPO from scratch "performs extremely poorly ... unable to learn a gait that performs even
   close to the baseline": judged strictly as its whole 95 % interval at or below half the BFG
   return (the ratio to BFG is printed).
2b. phase-DDPG from scratch, the same: the paper makes the claim of both learners, and each is
   judged on its own. Its phase clock runs at BFG's period, knowledge a learner from scratch
   should not have; 2b' judges the same learner given no period (its clock runs once per
   episode), when the grid has it.
3. A smaller action range helps: the BGPS-on-BFG returns at r <= 0.2 exceed those at r >= 0.3,
   with the 95 % Welch interval of the difference of the pooled means above 0.

**Resampling.** Every check is computed on the observed seeds and again on :data:`REPS`
bootstrap resamples of them (each cell's seeds drawn with replacement, independently of every
other cell, the choice of the best cell made again in each resample: :class:`Draws`). The share
of resamples in which the check holds is its probability; a problem's reading is *holds* at
:data:`HOLDS` or more, *fails* at :data:`FAILS` or less, *undecided* between. A gait, one
deterministic value, is the same in every resample. Each check names the learning cells it
resampled (:attr:`Check.cells`): a config's ``[seeding]`` rule gives those of an undecided check
more seeds (:mod:`swimbench.seeding`).

**Multiplicity.** A check on "the best of m cells" (the best small range) uses that cell's interval
at confidence 1 - 0.05 / m: Holm's first step, which is all an existence claim ("some small range
beats BFG") needs; it is valid whatever the dependence between the cells, unlike a bootstrap of the
maximum, which would need their joint distribution (the seeds of different cells are independent
runs, not paired).

A claim is *reproduced* when it holds in every problem of the grid, *not reproduced* as soon as
it fails in one, *undecided* when it fails nowhere but is undecided somewhere, and *cannot be
judged* when it fails nowhere but needs cells nobody ran (named) or a problem where it has no
meaning. The counts of each reading are printed, and the probability that it holds in every
problem judged.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field

import numpy as np
from scipy import stats as sps

from swimbench import methods as registry
from swimbench.reports.stats import CONFIDENCE, REPS
from swimbench.reports.table import Cell, fmt, fmt_pm

SMALL = 0.2  #: rad/s: action ranges at or below this count as small
POOR = 0.5  #: "extremely poorly": at most this fraction of BFG's return
HOLDS = 0.9  #: a problem's verdict holds when it holds in at least this share of resamples
FAILS = 0.1  #: ... and fails when it holds in at most this share
READINGS = ("holds", "fails", "undecided")


@dataclass
class Verdict:
    claim: str
    status: str                        # reproduced, not reproduced, undecided, cannot be judged
    lines: list[str] = field(default_factory=list)  # the evidence, one line per problem
    #: (problems where it holds, problems judged), for a claim judged problem by problem
    held: tuple[int, int] | None = None
    key: str = ""                      # its number on the report's pages: "1", "2a", "10", ...
    #: problem ("low-distance") -> the probability that the claim holds there
    problems: dict[str, float] = field(default_factory=dict)
    #: the probability that it holds in every problem judged (None: nothing judged)
    probability: float | None = None
    #: (holds, fails, undecided) counts of the problems judged
    readings: tuple[int, int, int] | None = None
    #: the checks it was concluded from, one per problem judged (what the seeding rule reads)
    checks: list["Check"] = field(default_factory=list)


class Draws:
    """The observed seeds of every cell and :data:`REPS` bootstrap resamples of them: for a cell
    of n trials, an index array (REPS + 1, n) whose row 0 is ``0 .. n-1`` (the observed seeds) and
    whose other rows are drawn with replacement. Each cell's draws depend only on its key and
    ``seed``, so every claim that reads a cell sees the same resamples of it."""

    def __init__(self, reps: int = REPS, seed: int = 0):
        self.reps, self.seed = reps, seed
        self._picks: dict[tuple, np.ndarray] = {}

    def picks(self, key: tuple, n: int) -> np.ndarray:
        """Trial indices (reps + 1, n) of the cell ``key`` with ``n`` trials."""
        if (key, n) not in self._picks:
            rng = np.random.default_rng([self.seed, zlib.crc32(repr(key).encode())])
            rows = rng.integers(0, n, size=(self.reps, n)) if n > 1 else np.zeros((self.reps, n),
                                                                                   dtype=int)
            self._picks[key, n] = np.vstack([np.arange(n)[None], rows])
        return self._picks[key, n]

    def of(self, cell: Cell) -> np.ndarray:
        """The cell's returns, resampled: (reps + 1, n)."""
        values = np.asarray(cell.values, dtype=float)
        return values[self.picks((cell.swimmer, cell.task, cell.method), values.size)]

    def rows(self) -> int:
        return self.reps + 1


def mean(x: np.ndarray) -> np.ndarray:
    return x.mean(axis=1)


def half_width(x: np.ndarray, confidence: float = CONFIDENCE) -> np.ndarray:
    """Half-width of the Student-t interval of each row's mean (0 for one value)."""
    n = x.shape[1]
    if n < 2:
        return np.zeros(x.shape[0])
    return sps.t.ppf(0.5 + confidence / 2, n - 1) * x.std(axis=1, ddof=1) / math.sqrt(n)


def low(x: np.ndarray, confidence: float = CONFIDENCE) -> np.ndarray:
    return mean(x) - half_width(x, confidence)


def high(x: np.ndarray, confidence: float = CONFIDENCE) -> np.ndarray:
    return mean(x) + half_width(x, confidence)


def holm_confidence(m: int, confidence: float = CONFIDENCE) -> float:
    """The confidence of the interval of the best of ``m`` cells: Holm's first step (1 - alpha/m)."""
    return 1 - (1 - confidence) / max(m, 1)


def best_of(draws: Draws, cells: list[Cell]) -> tuple[np.ndarray, np.ndarray]:
    """Of several cells, per row of the resamples: the best cell's index (by mean) and its
    Holm-corrected lower interval end. Returns (index (rows,), low end (rows,))."""
    confidence = holm_confidence(len(cells))
    x = [draws.of(c) for c in cells]
    means = np.stack([mean(v) for v in x])
    lows = np.stack([low(v, confidence) for v in x])
    index = means.argmax(axis=0)
    return index, lows[index, np.arange(means.shape[1])]


def holm_note(cells: list[Cell]) -> str:
    """How the observed best of ``cells`` reads with its Holm-corrected interval."""
    confidence = holm_confidence(len(cells))
    best = max(cells, key=lambda c: c.mean)
    if len(cells) < 2:
        return ""
    values = np.asarray(best.values, dtype=float)[None]
    return (f" (best of {len(cells)}: its {100 * confidence:.1f} % low end "
            f"{fmt(float(low(values, confidence)[0]))})")


def reading(probability: float) -> str:
    """holds, fails or undecided (:data:`HOLDS`, :data:`FAILS`)."""
    return "holds" if probability >= HOLDS else "fails" if probability <= FAILS else "undecided"


def fmt_probability(probability: float) -> str:
    """``probability`` to two decimals, an undecided one kept strictly between :data:`FAILS` and
    :data:`HOLDS` (0.895 prints 0.89, not 0.90), so the figure never reads against its word."""
    shown = round(probability, 2)
    if reading(probability) == "undecided":
        shown = min(max(shown, FAILS + 0.01), HOLDS - 0.01)
    return f"{shown:.2f}"


def read(*cells: Cell) -> tuple[tuple[str, str, str], ...]:
    """(swimmer, task, method id) of the learning cells among ``cells``: those whose seeds a
    check resamples (a gait is one deterministic value)."""
    return tuple(dict.fromkeys((c.swimmer, c.task, c.method) for c in cells
                               if registry.is_learned(c.method)))


@dataclass
class Check:
    """One claim on one problem: its evidence line, whether it holds in each row of the
    resamples (row 0: the observed seeds), and the learning cells whose seeds it resampled
    ((swimmer, task, method id); :func:`read`), to which more seeds would speak."""

    problem: str                       # "low-distance"
    line: str
    draws: np.ndarray                  # (rows,) bool
    cells: tuple[tuple[str, str, str], ...] = ()

    @property
    def observed(self) -> bool:
        return bool(self.draws[0])

    @property
    def probability(self) -> float:
        return float(self.draws[1:].mean()) if self.draws.size > 1 else float(self.draws[0])

    @property
    def reading(self) -> str:
        return reading(self.probability)


def interval(c: Cell) -> tuple[float, float]:
    half = c.ci95 or 0.0
    return c.mean - half, c.mean + half


def seeds_note(*cells: Cell) -> str:
    return " (one seed: no interval)" if any(c.ci95 is None and c.planned > 1 for c in cells) \
        else ""


def conclude(claim: str, checks: list[Check], missing: list[str], unjudged: list[str] = (),
             key: str = "", notes: list[str] = ()) -> Verdict:
    """The claim's verdict from its checks (module docstring): each check's line gets its
    probability and reading; ``notes`` (lines that do not count) follow; then the missing and
    the unjudged problems, and the counts."""
    lines = [f"{c.line}; P(holds) = {fmt_probability(c.probability)}: {c.reading}"
             for c in checks]
    lines += list(notes)
    if missing:
        lines.append(f"not run: {', '.join(sorted(set(missing)))}")
    if unjudged:
        lines.append(f"not judged: {'; '.join(unjudged)}")
    count = tuple(sum(c.reading == r for c in checks) for r in READINGS)
    probability = (float(np.all([c.draws[1:] if c.draws.size > 1 else c.draws
                                 for c in checks], axis=0).mean()) if checks else None)
    lines.append(f"holds in {count[0]} of {len(checks)} problems judged (fails in {count[1]}, "
                 f"undecided in {count[2]})" + ("" if probability is None else
                                                f"; P(holds in all) = {probability:.2f}"))
    if count[1]:
        status = "not reproduced"
    elif count[2]:
        status = "undecided"
    elif missing or unjudged or not checks:
        status = "cannot be judged"
    else:
        status = "reproduced"
    return Verdict(claim, status, lines, (count[0], len(checks)), key,
                   {c.problem: c.probability for c in checks}, probability, count, list(checks))


def unjudgeable(claim: str, reason: str, key: str = "") -> Verdict:
    """A claim the config gives no means to judge (a range, a learner it does not have)."""
    return Verdict(claim, "cannot be judged", [reason], key=key)


def non_positive_bfg(swimmer: str, task: str, bfg_return: float) -> str:
    """Why a claim stated as a multiple of BFG's return is not judged where that return is not
    positive (a protocol variant can make it so: a multiple of it then means nothing)."""
    return f"{swimmer}-{task}: BFG's return {fmt(bfg_return)} is not positive"


def _problem(s: str, t: str) -> str:
    return f"{s}-{t}"


def poor(cells: dict, draws: Draws, problems, methods: list[str], names: str, key: str,
         claim: str) -> Verdict:
    """Claims 2a, 2b and 10: every cell of ``methods`` has its whole 95 % interval at or below
    :data:`POOR` x BFG's return."""
    checks, missing, unjudged = [], [], []
    for s, t in problems:
        bfg = cells.get((s, t, registry.BFG.id))
        run = [cells.get((s, t, m)) for m in methods]
        absent = [m for m, c in zip(methods, run) if c is None or c.mean is None]
        if bfg is None or bfg.mean is None or absent:
            missing += [f"{s}-{t} {m}" for m in (absent or ["BFG"])]
            continue
        if bfg.mean <= 0:
            unjudged.append(non_positive_bfg(s, t, bfg.mean))
            continue
        holds = np.all([high(draws.of(c)) <= POOR * bfg.mean for c in run], axis=0)
        parts = ", ".join(f"{c.label} {fmt_pm(c)} ({c.mean / bfg.mean:.2f} x)" for c in run)
        word = "at most half" if len(run) == 1 else f"{'all' if len(run) > 2 else 'both'} at " \
                                                    "most half"
        checks.append(Check(_problem(s, t), f"{s} Re {t}: {parts} vs BFG {fmt(bfg.mean)}: "
                            f"{word if holds[0] else 'not ' + word}{seeds_note(*run)}", holds,
                            read(*run)))
    return conclude(claim, checks, missing, unjudged, key)


def judge(cells: list[Cell], problems, action_ranges, seed: int = 0,
          draws: Draws | None = None) -> list[Verdict]:
    """Claims 1, 2a, 2b and 3 (the module docstring), in order."""
    draws = draws or Draws(seed=seed)
    by = {(c.swimmer, c.task, c.method): c for c in cells}
    small = [r for r in action_ranges if r <= SMALL + 1e-12]
    large = [r for r in action_ranges if r > SMALL + 1e-12]
    verdicts = []

    # 1. small-range BGPS beats BFG
    claim = "BGPS with a small action range (r <= 0.2) beats BFG"
    checks, missing = [], []
    for s, t in problems:
        bfg = by.get((s, t, registry.BFG.id))
        cands = [by.get((s, t, registry.BGPS.column(r))) for r in small]
        run = [c for c in cands if c is not None and c.mean is not None]
        if bfg is None or bfg.mean is None or not run:
            missing += [f"{s}-{t} " + ("BFG" if bfg is None or bfg.mean is None
                                       else "BGPS r<=0.2")]
            continue
        _, lows = best_of(draws, run)
        holds = lows > bfg.mean
        best = max(run, key=lambda c: c.mean)
        checks.append(Check(_problem(s, t),
                            f"{s} Re {t}: best small range {best.label} {fmt_pm(best)}"
                            f"{holm_note(run)} vs BFG {fmt(bfg.mean)}: "
                            f"{'above' if holds[0] else 'not above'}{seeds_note(best)}", holds,
                            read(*run)))
    verdicts.append(conclude(claim, checks, missing, key="1") if small else
                    unjudgeable(claim, "no action range <= 0.2 in the config", "1"))

    # 2a and 2b. PPO and phase-DDPG from scratch perform extremely poorly: at most half of BFG;
    # 2b' the same for phase-DDPG given no period (when the grid has it)
    readings = [("2a", registry.PPO), ("2b", registry.PHASE_DDPG)]
    if any(c.method == registry.PHASE_DDPG_FREE.id for c in cells):
        readings.append(("2b'", registry.PHASE_DDPG_FREE))
    for key, method in readings:
        verdicts.append(poor(by, draws, problems, [method.id], method.label, key,
                             f"{method.label} from scratch performs extremely poorly (at most "
                             "half of BFG)"))

    # 3. a smaller action range helps
    claim = "A smaller action range helps (BGPS on BFG, r <= 0.2 against r >= 0.3)"
    checks, missing = [], []
    for s, t in problems if small and large else ():
        groups = []
        for rs in (small, large):
            found = [by[k] for r in rs if (k := (s, t, registry.BGPS.column(r))) in by
                     and by[k].values]
            groups.append(found)
        if not groups[0] or not groups[1]:
            missing.append(f"{s}-{t} BGPS " + ("r<=0.2" if not groups[0] else "r>=0.3"))
            continue
        a, b = (np.hstack([draws.of(c) for c in g]) for g in groups)
        lows = welch_low(a, b)
        holds = lows > 0
        checks.append(Check(_problem(s, t),
                            f"{s} Re {t}: mean at r<=0.2 {fmt(a[0].mean())} vs r>=0.3 "
                            f"{fmt(b[0].mean())}; difference {fmt(a[0].mean() - b[0].mean())}, "
                            f"95% Welch interval's lower end {fmt(float(lows[0]))}: "
                            f"{'helps' if holds[0] else 'not shown'}", holds,
                            read(*groups[0], *groups[1])))
    verdicts.append(conclude(claim, checks, missing, key="3") if small and large else
                    unjudgeable(claim, "needs action ranges both <= 0.2 and >= 0.3 in the config",
                                "3"))
    return verdicts


def welch_low(a: np.ndarray, b: np.ndarray, confidence: float = CONFIDENCE) -> np.ndarray:
    """Per row, the lower end of the Welch (unequal variances) t-interval of mean(a) - mean(b);
    a and b are (rows, n) and (rows, m). With fewer than two values on a side there is no
    interval, and the difference of the means is returned."""
    if a.shape[1] < 2 or b.shape[1] < 2:
        return mean(a) - mean(b)
    va, vb = a.var(axis=1, ddof=1) / a.shape[1], b.var(axis=1, ddof=1) / b.shape[1]
    se = np.sqrt(va + vb)
    with np.errstate(invalid="ignore", divide="ignore"):
        dof = (va + vb) ** 2 / (va ** 2 / (a.shape[1] - 1) + vb ** 2 / (b.shape[1] - 1))
    dof = np.where(np.isfinite(dof), dof, a.shape[1] + b.shape[1] - 2)
    return mean(a) - mean(b) - sps.t.ppf(0.5 + confidence / 2, dof) * se

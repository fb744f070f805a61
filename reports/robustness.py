"""The robustness track read back: every method's held-out returns under every setting, their IQM
with 95 % bootstrap intervals, and where closed loop overtakes open loop.

Scores are the returns of the held-out episodes (``[robustness]`` of the config; layout in
:mod:`swimbench.bench.layout`): for a controller one row of episodes, for a learner one row per
training seed, so (seeds, episodes). The IQM pools them (rliable's ``aggregate_iqm``); its interval
resamples seeds and episodes (:func:`swimbench.reports.stats.iqm_interval`). Only settings that
every seed of a method finished are scored; a method with none is "not run".

**Where closed loop overtakes open loop.** The open-loop reference is the Optimal-N gait replayed by
time (BFG when the Optimal-N gait was not evaluated). A closed-loop method (shape-feedback
tracking, MPC, every learner) *overtakes* it at a level when the 95 % interval of the IQM
difference (paired over the shared episodes, :func:`swimbench.reports.stats.iqm_difference`) lies
above 0, by more than ``TIE`` of the reference's IQM (float rounding is a tie). For each problem
and perturbation the verdict names the lowest level at which each method
overtakes (level 0: already unperturbed) with both IQMs, or says that none does and names the best
closed-loop method at the highest level.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swimbench import methods as registry
from swimbench.bench.config import CONTROLLERS
from swimbench.bench.layout import method_label, robustness_path
from swimbench.io import read_json
from swimbench.protocol import EPISODE_STEPS, LEARN_STEPS
from swimbench.reports import stats

#: the open-loop methods (played by the clock); every other method closes the loop
OPEN_LOOP = (registry.BFG.id, registry.OPTIMAL.id)
#: A closed-loop method overtakes only by more than this fraction of the reference's IQM (at
#: least of 1): under model mismatch the tracker plays the open-loop shapes exactly (no shape
#: error to correct) and its returns differ from the open loop's by float rounding (5e-13 on a
#: return of 268.5 in the published track), which must not count.
TIE = 1e-9


@dataclass(frozen=True)
class Player:
    """One method of the track: a controller, or a learner trained nominally or with DR."""

    method: str
    dr: bool = False

    @property
    def learned(self) -> bool:
        return self.method not in CONTROLLERS

    @property
    def key(self) -> str:
        return self.method + ("+dr" if self.dr else "")


@dataclass
class Score:
    """IQM and 95 % interval of one player under one setting; ``values`` (seeds, episodes)."""

    values: np.ndarray
    iqm: float
    low: float
    high: float


@dataclass
class Track:
    """The robustness results of a results directory (empty ``scores`` when none finished)."""

    settings: list[tuple[str, dict | None]]
    players: list[Player]
    scores: dict = field(default_factory=dict)   # (swimmer, task, player key, setting) -> Score
    mpc_solve_s: list[float] = field(default_factory=list)  # every MPC step's solve, wall s
    wall_s: float = 0.0                          # the episodes' total wall time

    def score(self, swimmer: str, task: str, player: Player, setting: str) -> Score | None:
        return self.scores.get((swimmer, task, player.key, setting))


def players(rob) -> list[Player]:
    """The track's methods in the page's order: controllers, then each learner nominal and DR."""
    return [Player(m) for m in rob.controllers] + [
        Player(m, dr) for m in rob.learners for dr in (False, True)]


def label(player: Player, config) -> str:
    """``Optimal-3 (open loop)``, ``Optimal-3 tracked``, ``MPC (H=10)``, ``PPO``, ``PPO (DR)``."""
    harmonics = config.optimise.harmonics
    if player.method == "tracking":
        return f"Optimal-{harmonics} tracked"
    if player.method == "mpc":
        return f"MPC (H={config.robustness.mpc_horizon})"
    name = method_label(player.method, harmonics)
    if player.method in OPEN_LOOP:
        return f"{name} (open loop)"
    return f"{name} (DR)" if player.dr else name


def load_track(res, reps: int = stats.REPS) -> Track | None:
    """The finished robustness files of ``res`` (a :class:`swimbench.reports.results.Results`)
    with their IQMs, or None when its config has no robustness track."""
    rob = res.config.robustness
    if rob is None:
        return None
    track = Track(settings=rob.settings, players=players(rob))
    for swimmer, task in res.config.problems:
        for player in track.players:
            seeds = res.config.seeds if player.learned else [None]
            for setting, _ in track.settings:
                rows = []
                for seed in seeds:
                    path = robustness_path(res.out, swimmer, task, player.method, setting, seed,
                                           player.dr)
                    if not path.exists():
                        break
                    record = read_json(path)
                    rows.append(record["returns"])
                    track.wall_s += record["wall_time_s"]
                    for episode in record.get("mpc", []):
                        track.mpc_solve_s += episode["solve_s"]
                if len(rows) == len(seeds):
                    values = np.array(rows, dtype=float)
                    centre, (low, high) = stats.iqm_interval(values, reps=reps)
                    track.scores[(swimmer, task, player.key, setting)] = Score(values, centre,
                                                                               low, high)
    return track


def exercise_only(config) -> str | None:
    """Why these numbers are not a result (shortened episodes, or learners below the paper's
    budget), or None."""
    rob, why = config.robustness, []
    if rob.steps < EPISODE_STEPS:
        why.append(f"episodes of {rob.steps} steps (the protocol: {EPISODE_STEPS})")
    if rob.learners and config.learn.steps < LEARN_STEPS:
        why.append(f"learners trained {config.learn.steps:,} steps (the paper: {LEARN_STEPS:,})")
    if rob.episodes < 10:
        why.append(f"{rob.episodes} held-out episode(s) per setting")
    return "; ".join(why) or None


def reference(track: Track, config) -> Player | None:
    """The open-loop reference: the Optimal-N gait, else BFG, as far as it was played."""
    for method in OPEN_LOOP[::-1]:
        if method in config.robustness.controllers:
            return Player(method)
    return None


def _fmt(s: Score) -> str:
    return f"{s.iqm:.1f} [{s.low:.1f}, {s.high:.1f}]"


@dataclass
class Overtaking:
    """Closed loop against open loop on one problem and perturbation, level by level (0 first).

    ``winners``: (player, lowest level at which it overtakes, IQM difference, its interval,
    the player's score, the reference's score there); ``best``: the best closed-loop player at
    the highest level and its score (None when none was run there)."""

    swimmer: str
    task: str
    perturbation: str
    reference: Player
    levels: list[float]
    reference_scores: list[Score | None]
    winners: list[tuple] = field(default_factory=list)
    best: tuple | None = None

    @property
    def judged(self) -> bool:
        return all(s is not None for s in self.reference_scores)


def overtaking(track: Track, config, swimmer: str, task: str, perturbation: str,
               reps: int = stats.REPS) -> Overtaking | None:
    """Where each closed-loop method overtakes the open-loop reference (see the module
    docstring); None without an open-loop reference in the track."""
    ref = reference(track, config)
    if ref is None:
        return None
    levels = [0.0, *config.robustness.levels]
    names = ["nominal"] + [f"{perturbation}-{lv:g}" for lv in config.robustness.levels]
    result = Overtaking(swimmer, task, perturbation, ref, levels,
                        [track.score(swimmer, task, ref, n) for n in names])
    if not result.judged:
        return result
    for player in track.players:
        if player.method in OPEN_LOOP:
            continue
        mine = [track.score(swimmer, task, player, n) for n in names]
        if mine[-1] is not None and (result.best is None or mine[-1].iqm > result.best[1].iqm):
            result.best = (player, mine[-1])
        for level, own, theirs in zip(levels, mine, result.reference_scores):
            if own is None:
                continue
            diff, (low, high) = stats.iqm_difference(own.values, theirs.values, reps=reps)
            if low > TIE * max(1.0, abs(theirs.iqm)):
                result.winners.append((player, level, diff, (low, high), own, theirs))
                break
    return result


def verdict_lines(o: Overtaking, config) -> list[str]:
    """The verdict of one problem and perturbation, naming the numbers."""
    ref, top = label(o.reference, config), f"{o.levels[-1]:g}"
    head = f"{o.swimmer}-{o.task}, {o.perturbation}:"
    if not o.judged:
        return [f"{head} {ref} not run at every level: cannot be judged"]
    first, last = o.reference_scores[0], o.reference_scores[-1]
    lines = [f"{head} {ref} {first.iqm:.1f} unperturbed, {_fmt(last)} at level {top}"]
    if o.winners:
        parts = [f"{label(p, config)} "
                 f"{'already unperturbed' if level == 0 else f'from {level:g}'} "
                 f"({own.iqm:.1f} against {theirs.iqm:.1f}: {diff:+.1f} [{low:+.1f}, {high:+.1f}])"
                 for p, level, diff, (low, high), own, theirs in o.winners]
        lines.append("overtaken by " + "; ".join(parts))
    elif o.best is not None:
        lines.append(f"not overtaken at any level; the best closed loop at {top}: "
                     f"{label(o.best[0], config)} {_fmt(o.best[1])}")
    else:
        lines.append("not overtaken (no closed-loop method was run)")
    return lines


def summary(results: list[Overtaking], config) -> str:
    """One sentence over every problem and perturbation judged."""
    judged = [o for o in results if o.judged]
    if not judged:
        return "Nothing can be judged yet: the open-loop reference has not been played at " \
               "every level."
    ref = label(judged[0].reference, config)
    any_win = [o for o in judged if o.winners]
    only_perturbed = [o for o in judged if o.winners and all(w[1] > 0 for w in o.winners)]
    learned = [o for o in judged if any(w[0].learned for w in o.winners)]
    return (f"Closed loop overtakes {ref} in {len(any_win)} of {len(judged)} (problem, "
            f"perturbation) pairs; in {len(only_perturbed)} of them only once perturbed (not "
            f"unperturbed); a learner overtakes it in {len(learned)}.")

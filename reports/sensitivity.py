"""Which of the paper's verdicts survive the choices it did not state: the ``[sensitivity]`` study.

A config's ``[sensitivity]`` section runs its key cells again under protocol variants
(:mod:`swimbench.variants`; results under ``variants/NAME/``). Here every protocol (the default and
each variant) is read as its own grid of key cells (:func:`swimbench.reports.results.load_variants`),
its table built (:func:`swimbench.reports.table.build_table`: means, 95 % intervals, % of *that
protocol's* ceiling) and the paper's claims judged on it exactly as the verdict pages judge them
(:func:`swimbench.reports.verdicts.judge`, :func:`swimbench.reports.claims.judge_further`, and
with the tuned PPO among the key cells the fair fight's
:func:`swimbench.reports.fairfight.judge_fair_fight`). A claim
*flips* under a variant when in some problem it holds under one protocol and fails under the other
(:mod:`swimbench.reports.verdicts` reads each problem by the probability that it holds when the
seeds are resampled), and the two probabilities differ by more than the default protocol's rerun
differs from the reference grid (the paper grid, more seeds: :func:`noise`), the noise of rerunning
the same protocol. A move into or out of *undecided*, or a reversal within the noise, is listed
apart; a claim that cannot be judged under one of them does not flip, and says so.

The default protocol is judged on the same key cells as the variants (not on the whole grid the
verdict pages judge), so that a flip is the variant's doing. When the key cells leave out
phase-DDPG, claim 2b cannot be judged, and claim 7 (which sets BGPS against PPO *and* phase-DDPG)
gets a PPO-only reading with the same rule, numbered 7'.
"""

from __future__ import annotations

from dataclasses import dataclass

from swimbench import methods as registry
from swimbench.bench.layout import is_learned
from swimbench.reports.claims import GAP_SHARE, judge_further, speed
from swimbench.reports.fairfight import judge_fair_fight
from swimbench.reports.results import Results, load_variants
from swimbench.reports.table import Cell, build_table, cell_dict
from swimbench.reports.verdicts import Verdict, judge, reading

DEFAULT = "default"  #: the name of the default protocol in the tables and the JSON


@dataclass
class Protocol:
    """One protocol's key cells: ``name`` (``default`` or the variant's), its results, table
    and numbered verdicts (claim number -> verdict; 7' when phase-DDPG is not a key
    cell)."""

    name: str
    label: str
    res: Results
    cells: list[Cell]
    verdicts: dict[str, Verdict]


def _ppo_speed(res: Results, problems, action_ranges) -> Verdict:
    """Claim 7 with PPO alone: small-range BGPS closes its gap to the ceiling sooner (medians)."""
    return speed(res, problems, action_ranges, rivals=("PPO",), key="7'",
                 claim=f"Small-range BGPS closes {GAP_SHARE:.0%} of its gap to the ceiling in "
                       "fewer steps than PPO (PPO alone)")


def _order(key: str) -> tuple:
    number = int("".join(ch for ch in key if ch.isdigit()))
    return number, key


def numbered_verdicts(res: Results, cells: list[Cell]) -> dict[str, Verdict]:
    """Claims 1-9 as the verdict pages number them (:func:`judge`, then
    :func:`judge_further`), the fair fight's 10-12 when a library learner is among the methods
    (:func:`judge_fair_fight`), and 7' when phase-DDPG is not among the methods."""
    config = res.config
    table = judge(cells, config.problems, config.learn.action_ranges)
    further = judge_further(res, cells)
    fair = judge_fair_fight(cells, config.problems, config.methods, config.learn.action_ranges)
    out = {v.key: v for v in table + further + fair}
    if registry.PHASE_DDPG.id not in config.methods and registry.PPO.id in config.methods:
        out["7'"] = _ppo_speed(res, config.problems, config.learn.action_ranges)
    return dict(sorted(out.items(), key=lambda kv: _order(kv[0])))


def protocols(res: Results) -> list[Protocol]:
    """The default protocol's key cells, then each variant's, in the config's order (empty for
    a results directory without ``[sensitivity]``)."""
    if not res.config.variants:
        return []
    default, variants = load_variants(res)
    out = []
    for name, grid in [(DEFAULT, default), *variants.items()]:
        cells = build_table(grid)
        label = "the default protocol" if grid.config.variant is None else \
            grid.config.variant.label()
        out.append(Protocol(name, label, grid, cells, numbered_verdicts(grid, cells)))
    return out


def judged(v: Verdict) -> bool:
    return v.status in ("reproduced", "not reproduced", "undecided")


def noise(default: Protocol, reference: dict[str, Verdict] | None) -> dict[tuple[str, str], float]:
    """(claim, problem) -> how far the default protocol's rerun moves the probability that the
    claim holds there from the reference grid's (``reference``: its verdicts by number, e.g. the
    paper grid's, with more seeds): the yardstick a variant's change must beat to count as a flip.
    Empty without a reference."""
    if reference is None:
        return {}
    return {(k, problem): abs(p - reference[k].problems[problem])
            for k, v in default.verdicts.items() if k in reference
            for problem, p in v.problems.items() if problem in reference[k].problems}


def flips(default: Protocol, variant: Protocol,
          yardstick: dict[tuple[str, str], float] | None = None) -> list[str]:
    """The claim numbers that reverse in some problem between the two protocols (holds under one,
    fails under the other), by more in probability than the default rerun's own distance from
    the reference grid there (``yardstick``, :func:`noise`; without one, any reversal counts). A
    move into or out of *undecided* is no flip: :func:`within_noise` lists it."""
    return [k for k, v in variant.verdicts.items() if k in default.verdicts
            and _flipped(k, default.verdicts[k], v, yardstick)]


def _flipped(key: str, default: Verdict, variant: Verdict, yardstick) -> list[str]:
    out = []
    for problem, p in variant.problems.items():
        if problem not in default.problems:
            continue
        q = default.problems[problem]
        beyond = yardstick is None or (key, problem) not in yardstick \
            or abs(p - q) > yardstick[key, problem]
        if {reading(p), reading(q)} == {"holds", "fails"} and beyond:
            out.append(problem)
    return out


def within_noise(default: Protocol, variant: Protocol, yardstick) -> dict[str, list[str]]:
    """Claim number -> the problems where the reading changes without a flip: into or out of
    *undecided*, or a reversal no larger than the noise."""
    out = {}
    for k, v in variant.verdicts.items():
        if k not in default.verdicts:
            continue
        moved = [problem for problem, p in v.problems.items()
                 if problem in default.verdicts[k].problems
                 and reading(p) != reading(default.verdicts[k].problems[problem])]
        kept = _flipped(k, default.verdicts[k], v, yardstick)
        if quiet := [problem for problem in moved if problem not in kept]:
            out[k] = quiet
    return out


def summary(res: Results, found: list[Protocol] | None = None,
            reference: dict[str, Verdict] | None = None) -> dict | None:
    """Everything the sensitivity pages show, as plain JSON values (``None`` without
    ``[sensitivity]``): per protocol its variant, the problems it changes, its cells and its
    verdicts (with each problem's probability); per variant the claims that flip beyond the noise
    (:func:`flips`), the changes within it, and the claims judged under only one of the two
    protocols. ``found``: :func:`protocols` of ``res``, if already computed; ``reference``: the
    verdicts of the grid the default rerun is measured against (:func:`noise`)."""
    found = protocols(res) if found is None else found
    if not found:
        return None
    default = found[0]
    yardstick = noise(default, reference)
    out = {"key_methods": list(default.res.config.methods),
           "key_action_ranges": list(default.res.config.learn.action_ranges),
           "claims": {k: v.claim for k, v in default.verdicts.items()},
           "noise": None if reference is None else {
               f"{k} {problem}": round(d, 6) for (k, problem), d in sorted(yardstick.items())},
           "protocols": []}
    for p in found:
        variant = p.res.config.variant
        entry = {"name": p.name, "label": p.label,
                 "variant": None if variant is None else variant.to_dict(),
                 "changes": [f"{s}-{t}" for s, t in p.res.config.problems
                             if variant is None or variant.acts_on(s, t)],
                 # learners' trials read from the default protocol on problems it changes
                 "default_trials": [] if variant is None else [
                     f"{s}-{t} {m}" for s, t in p.res.config.problems
                     for m in variant.left_to_default(s, t, filter(is_learned, p.res.methods))],
                 "cells": [cell_dict(c) for c in p.cells],
                 "verdicts": {k: {"claim": v.claim, "status": v.status,
                                  "held": None if v.held is None else list(v.held),
                                  "probability": v.probability,
                                  "problems": v.problems,
                                  "lines": v.lines}
                              for k, v in p.verdicts.items()}}
        if p is not default:
            entry["flips"] = flips(default, p, yardstick or None)
            entry["within_noise"] = within_noise(default, p, yardstick)
            entry["judged_once"] = [k for k, v in p.verdicts.items()
                                    if k in default.verdicts
                                    and judged(v) != judged(default.verdicts[k])]
        out["protocols"].append(entry)
    return out

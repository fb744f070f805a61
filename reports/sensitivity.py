"""Which of the paper's verdicts survive the choices it did not state: the ``[sensitivity]`` study.

A config's ``[sensitivity]`` section runs its key cells again under protocol variants
(:mod:`swimbench.variants`; results under ``variants/NAME/``). Here every protocol (the default and
each variant) is read as its own grid of key cells (:func:`swimbench.reports.results.load_variants`),
its table built (:func:`swimbench.reports.table.build_table`: means, 95 % intervals, % of *that
protocol's* ceiling) and the paper's claims judged on it exactly as the verdict pages judge them
(:func:`swimbench.reports.verdicts.judge`, :func:`swimbench.reports.claims.judge_further`, and
with the tuned PPO among the key cells the fair fight's
:func:`swimbench.reports.fairfight.judge_fair_fight`). A claim
*flips* under a variant when it is judged under both protocols and the two verdicts differ
(reproduced against not reproduced); a claim that cannot be judged under one of them does not
flip, and says so.

The default protocol is judged on the same key cells as the variants (not on the whole grid the
verdict pages judge), so that a flip is the variant's doing. When the key cells leave out
phase-DDPG, claims 2 and 7 (which set PPO *and* phase-DDPG against BFG and BGPS) cannot be judged;
each then gets a PPO-only reading with the same rule, numbered 2' and 7'.
"""

from __future__ import annotations

from dataclasses import dataclass

from swimbench import methods as registry
from swimbench.bench.layout import is_learned
from swimbench.reports.claims import AHEAD, judge_further, speed
from swimbench.reports.fairfight import judge_fair_fight
from swimbench.reports.results import Results, load_variants
from swimbench.reports.table import Cell, build_table, cell_dict, fmt, fmt_pm
from swimbench.reports.verdicts import (POOR, Verdict, conclude, interval, judge,
                                        non_positive_bfg)

DEFAULT = "default"  #: the name of the default protocol in the tables and the JSON


@dataclass
class Protocol:
    """One protocol's key cells: ``name`` (``default`` or the variant's), its results, table
    and numbered verdicts (claim number -> verdict; 2' and 7' when phase-DDPG is not a key
    cell)."""

    name: str
    label: str
    res: Results
    cells: list[Cell]
    verdicts: dict[str, Verdict]


def _ppo_poor(cells: list[Cell], problems) -> Verdict:
    """Claim 2 with PPO alone: its whole 95 % interval at or below half of BFG's return."""
    by = {(c.swimmer, c.task, c.method): c for c in cells}
    lines, held, missing, unjudged = [], [], [], []
    for s, t in problems:
        bfg, ppo = by.get((s, t, registry.BFG.id)), by.get((s, t, registry.PPO.id))
        if bfg is None or bfg.mean is None or ppo is None or ppo.mean is None:
            missing.append(f"{s}-{t} " + ("BFG" if bfg is None or bfg.mean is None else "PPO"))
            continue
        if bfg.mean <= 0:
            unjudged.append(non_positive_bfg(s, t, bfg.mean))
            continue
        ok = interval(ppo)[1] <= POOR * bfg.mean
        held.append(ok)
        lines.append(f"{s} Re {t}: PPO {fmt_pm(ppo)} ({ppo.mean / bfg.mean:.2f} x) vs BFG "
                     f"{fmt(bfg.mean)}: "
                     + ("at most half" if ok else "more than half"))
    return conclude("PPO from scratch performs extremely poorly (at most half of BFG; "
                    "PPO alone)", lines, held, missing, unjudged)


def _ppo_speed(res: Results, problems, action_ranges) -> Verdict:
    """Claim 7 with PPO alone: small-range BGPS reaches AHEAD x BFG in fewer steps (medians)."""
    return speed(res, problems, action_ranges, rivals=("PPO",),
                 claim=f"Small-range BGPS reaches {AHEAD:g} x BFG in fewer steps than PPO (PPO "
                       f"alone)")


def numbered_verdicts(res: Results, cells: list[Cell]) -> dict[str, Verdict]:
    """Claims 1-9 as the verdict pages number them (:func:`judge`, then
    :func:`judge_further`), the fair fight's 10-12 when a library learner is among the methods
    (:func:`judge_fair_fight`), and 2' and 7' when phase-DDPG is not among the methods."""
    config = res.config
    table = judge(cells, config.problems, config.learn.action_ranges)
    further = judge_further(res, cells)
    fair = judge_fair_fight(cells, config.problems, config.methods, config.learn.action_ranges)
    out = {str(k): v for k, v in enumerate(table + further + fair, 1)}
    if registry.PHASE_DDPG.id not in config.methods and registry.PPO.id in config.methods:
        out["2'"] = _ppo_poor(cells, config.problems)
        out["7'"] = _ppo_speed(res, config.problems, config.learn.action_ranges)
    return dict(sorted(out.items(), key=lambda kv: (int(kv[0].rstrip("'")), kv[0])))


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
    return v.status in ("reproduced", "not reproduced")


def flips(default: Protocol, variant: Protocol) -> list[str]:
    """The claim numbers whose verdict differs between the two protocols, both judged."""
    return [k for k, v in variant.verdicts.items()
            if k in default.verdicts and judged(v) and judged(default.verdicts[k])
            and v.status != default.verdicts[k].status]


def summary(res: Results, found: list[Protocol] | None = None) -> dict | None:
    """Everything the sensitivity pages show, as plain JSON values (``None`` without
    ``[sensitivity]``): per protocol its variant, the problems it changes, its cells and its
    verdicts; per variant the claims that flip and the claims judged under only one of the two
    protocols. ``found``: :func:`protocols` of ``res``, if already computed."""
    found = protocols(res) if found is None else found
    if not found:
        return None
    default = found[0]
    out = {"key_methods": list(default.res.config.methods),
           "key_action_ranges": list(default.res.config.learn.action_ranges),
           "claims": {k: v.claim for k, v in default.verdicts.items()}, "protocols": []}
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
                                  "lines": v.lines}
                              for k, v in p.verdicts.items()}}
        if p is not default:
            entry["flips"] = flips(default, p)
            entry["judged_once"] = [k for k, v in p.verdicts.items()
                                    if k in default.verdicts
                                    and judged(v) != judged(default.verdicts[k])]
        out["protocols"].append(entry)
    return out


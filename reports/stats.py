"""Statistics over seeds: Student-t intervals for the table, bootstrap bands for the curves,
rliable's aggregate metrics (Agarwal et al., "Deep RL at the Edge of the Statistical Precipice",
NeurIPS 2021) with stratified-bootstrap intervals for the aggregate page, and the robustness
track's IQM over training seeds and held-out episodes with a two-way bootstrap
(:func:`iqm_interval`, :func:`iqm_difference`).

Scores are episode returns; across problems (swimmer x task) they are compared as fractions of the
problem's ceiling, the best open-loop return (``docs/design.md``, "Reference optima"), so 1.0 is
optimal.
"""

from __future__ import annotations

import numpy as np
from scipy import stats as sps

CONFIDENCE = 0.95
#: bootstrap resamples: enough for stable 95 % percentile intervals, quick on 2 cores
REPS = 2000


def mean_ci(values, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Mean and the half-width of its Student-t confidence interval over seeds.

    One value has no spread: the half-width is NaN (printed as "n=1"). No value raises.
    """
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        raise ValueError("no values")
    mean = float(values.mean())
    if values.size == 1:
        return mean, float("nan")
    sem = values.std(ddof=1) / np.sqrt(values.size)
    return mean, float(sps.t.ppf(0.5 + confidence / 2, values.size - 1) * sem)


def iqm(values, axis=None):
    """Interquartile mean: the mean of the middle 50 % (25 % trimmed from each end)."""
    return sps.trim_mean(np.asarray(values, dtype=float), 0.25, axis=axis)


def iqm_band(curves, confidence: float = CONFIDENCE, reps: int = REPS, seed: int = 0):
    """IQM over seeds at every point of aligned curves (seeds, points), with a percentile
    bootstrap interval that resamples the seeds. Returns (iqm, low, high), each (points,)."""
    curves = np.asarray(curves, dtype=float)
    centre = iqm(curves, axis=0)
    if curves.shape[0] < 2:
        return centre, centre.copy(), centre.copy()
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, curves.shape[0], size=(reps, curves.shape[0]))
    boot = iqm(curves[picks], axis=1)  # (reps, points)
    tail = (1 - confidence) / 2 * 100
    low, high = np.percentile(boot, [tail, 100 - tail], axis=0)
    return centre, low, high


def _rliable_metrics():
    # imported here: rliable (with arch and pandas) takes about 1.4 s, paid only by a report
    from rliable import metrics

    return metrics


def stratified_indices(runs: int, tasks: int, reps: int, rng) -> np.ndarray:
    """Stratified bootstrap (rliable's ``StratifiedBootstrap``): in every task (problem) the runs
    are resampled with replacement, independently. Returns run indices (reps, runs, tasks)."""
    return rng.integers(0, runs, size=(reps, runs, tasks))


def _resample(scores: np.ndarray, picks: np.ndarray) -> np.ndarray:
    return scores[picks, np.arange(scores.shape[1])]  # (reps, runs, tasks)


def _percentiles(boot: np.ndarray, confidence: float) -> tuple[np.ndarray, np.ndarray]:
    tail = (1 - confidence) / 2 * 100
    low, high = np.percentile(boot, [tail, 100 - tail], axis=0)
    return low, high


def aggregate_iqm(scores: dict[str, np.ndarray], reps: int = REPS, seed: int = 0):
    """IQM over all runs and problems (rliable's ``aggregate_iqm``) with 95 % stratified-bootstrap
    percentile intervals, as rliable's ``get_interval_estimates`` computes them. The bootstrap is
    vectorised here: rliable's own loop (through arch) took minutes for this grid.

    :param scores: method -> normalised scores (runs, problems).
    :return: (point, interval): method -> float, method -> (low, high).
    """
    metrics = _rliable_metrics()
    rng = np.random.default_rng(seed)
    point, interval = {}, {}
    for name, x in scores.items():
        x = np.asarray(x, dtype=float)
        point[name] = float(metrics.aggregate_iqm(x))
        boot = _resample(x, stratified_indices(*x.shape, reps, rng))
        values = iqm(boot.reshape(reps, -1), axis=1)
        low, high = _percentiles(values, CONFIDENCE)
        interval[name] = (float(low), float(high))
    return point, interval


def _p_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) averaged over problems, for stacks (..., runs, problems): per problem the
    Mann-Whitney statistic over all run pairs, ties counted one half (rliable's definition)."""
    gt = (x[..., :, None, :] > y[..., None, :, :]).mean(axis=(-3, -2))
    eq = (x[..., :, None, :] == y[..., None, :, :]).mean(axis=(-3, -2))
    return (gt + 0.5 * eq).mean(axis=-1)


def probability_of_improvement(pairs: dict[str, tuple[np.ndarray, np.ndarray]],
                               reps: int = REPS, seed: int = 0):
    """P(X > Y) for each pair "X,Y" -> (scores X, scores Y), each (runs, problems), with
    stratified-bootstrap intervals (X and Y resampled independently). The point estimate is
    rliable's ``probability_of_improvement``. Returns (point, interval) as
    :func:`aggregate_iqm`."""
    metrics = _rliable_metrics()
    rng = np.random.default_rng(seed)
    point, interval = {}, {}
    for name, (x, y) in pairs.items():
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        point[name] = float(metrics.probability_of_improvement(x, y))
        bx = _resample(x, stratified_indices(*x.shape, reps, rng))
        by = _resample(y, stratified_indices(*y.shape, reps, rng))
        low, high = _percentiles(_p_improvement(bx, by), CONFIDENCE)
        interval[name] = (float(low), float(high))
    return point, interval


def performance_profiles(scores: dict[str, np.ndarray], taus, reps: int = REPS, seed: int = 0):
    """Score distributions (rliable's performance profiles): the fraction of runs, over all runs
    and problems, with normalised score > tau, with stratified-bootstrap bands.
    Returns (profiles, bands): method -> (len(taus),), method -> (2, len(taus))."""
    taus = np.asarray(taus, dtype=float)
    rng = np.random.default_rng(seed)
    profiles, bands = {}, {}
    for name, x in scores.items():
        x = np.asarray(x, dtype=float)
        profiles[name] = (x.reshape(-1, 1) > taus).mean(axis=0)
        boot = _resample(x, stratified_indices(*x.shape, reps, rng)).reshape(reps, -1)
        fractions = (boot[:, :, None] > taus).mean(axis=1)  # (reps, taus)
        bands[name] = np.stack(_percentiles(fractions, CONFIDENCE))
    return profiles, bands


def _two_way_picks(shape: tuple[int, int], reps: int, rng, episode_picks=None):
    """Bootstrap indices for scores (seeds, episodes): seeds (reps, seeds) and episodes
    (reps, episodes), each resampled with replacement, independently (given episode picks are
    reused: two methods played on the same held-out episodes are resampled together)."""
    seeds, episodes = shape
    seed_picks = rng.integers(0, seeds, size=(reps, seeds))
    if episode_picks is None:
        episode_picks = rng.integers(0, episodes, size=(reps, episodes))
    return seed_picks, episode_picks


def _boot_iqm(x: np.ndarray, seed_picks: np.ndarray, episode_picks: np.ndarray) -> np.ndarray:
    boot = x[seed_picks[:, :, None], episode_picks[:, None, :]]  # (reps, seeds, episodes)
    return iqm(boot.reshape(len(boot), -1), axis=1)


def iqm_interval(scores, reps: int = REPS, seed: int = 0):
    """IQM of held-out returns (seeds, episodes) -- rliable's ``aggregate_iqm`` over all of them --
    with a 95 % percentile interval from a two-way bootstrap that resamples the training seeds
    and the held-out episodes independently (a controller is one "seed": its episodes alone).
    Returns (iqm, (low, high))."""
    x = np.asarray(scores, dtype=float)
    rng = np.random.default_rng(seed)
    values = _boot_iqm(x, *_two_way_picks(x.shape, reps, rng))
    low, high = _percentiles(values, CONFIDENCE)
    return float(_rliable_metrics().aggregate_iqm(x)), (float(low), float(high))


def iqm_difference(x, y, reps: int = REPS, seed: int = 0):
    """IQM(x) - IQM(y) for held-out returns (seeds, episodes) of two methods on the same episodes
    (the same seeds, so the same disturbances), with a 95 % interval from the two-way bootstrap:
    the episodes resampled together for both (paired), each method's seeds on their own.
    Returns (difference, (low, high))."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"the two methods were played on different episodes: {x.shape[1]} "
                         f"against {y.shape[1]}")
    rng = np.random.default_rng(seed)
    seeds_x, episodes = _two_way_picks(x.shape, reps, rng)
    seeds_y, _ = _two_way_picks(y.shape, reps, rng, episodes)
    diff = _boot_iqm(x, seeds_x, episodes) - _boot_iqm(y, seeds_y, episodes)
    low, high = _percentiles(diff, CONFIDENCE)
    return float(iqm(x) - iqm(y)), (float(low), float(high))

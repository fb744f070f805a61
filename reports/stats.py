"""Statistics over seeds: Student-t intervals for the table, bootstrap bands for the curves, and
rliable's aggregate metrics (Agarwal et al., "Deep RL at the Edge of the Statistical Precipice",
NeurIPS 2021) for the aggregate page.

Scores are episode returns; across problems (swimmer x task) they are compared as fractions of the
problem's ceiling, the best open-loop return (DESIGN.md, "Reference optima"), so 1.0 is optimal.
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


def _rliable():
    import warnings

    # arch (rliable's bootstrap) warns that RandomState is deprecated; the results do not change
    warnings.filterwarnings("ignore", category=FutureWarning, module="arch")
    from rliable import library as rly
    from rliable import metrics

    return rly, metrics


def aggregate_iqm(scores: dict[str, np.ndarray], reps: int = REPS, seed: int = 0):
    """rliable IQM over runs and problems, with stratified-bootstrap CIs.

    :param scores: method -> normalised scores (runs, problems).
    :return: (point, interval): method -> float, method -> (low, high).
    """
    rly, metrics = _rliable()
    point, interval = rly.get_interval_estimates(
        scores, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps,
        confidence_interval_size=CONFIDENCE, random_state=np.random.RandomState(seed))
    return ({k: float(v[0]) for k, v in point.items()},
            {k: (float(v[0, 0]), float(v[1, 0])) for k, v in interval.items()})


def probability_of_improvement(pairs: dict[str, tuple[np.ndarray, np.ndarray]],
                               reps: int = REPS, seed: int = 0):
    """P(X > Y) for each pair "X,Y" -> (scores X, scores Y), each (runs, problems), with
    stratified-bootstrap CIs. Returns (point, interval) as in :func:`aggregate_iqm`."""
    rly, metrics = _rliable()
    point, interval = rly.get_interval_estimates(
        pairs, metrics.probability_of_improvement, reps=reps,
        confidence_interval_size=CONFIDENCE, random_state=np.random.RandomState(seed))
    return ({k: float(np.squeeze(v)) for k, v in point.items()},
            {k: (float(np.ravel(v)[0]), float(np.ravel(v)[1])) for k, v in interval.items()})


def performance_profiles(scores: dict[str, np.ndarray], taus, reps: int = REPS, seed: int = 0):
    """Fraction of runs with normalised score > tau, for each tau, with bootstrap CIs.
    Returns (profiles, intervals): method -> (len(taus),), method -> (2, len(taus))."""
    rly, _ = _rliable()
    np.random.seed(seed)  # rliable's profile bootstrap draws from the global generator
    return rly.create_performance_profile(scores, np.asarray(taus, dtype=float), reps=reps,
                                          confidence_interval_size=CONFIDENCE)

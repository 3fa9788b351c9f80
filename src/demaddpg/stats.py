"""The statistics of every reported number, in one place: `evaluate`, `report`, `demo` and the sweep
summary all call these (numpy and scipy only, so `training` and `tools` both may import it).

- `summary_stats`: mean ± 95% Student-t half-width over seeds, the `{mean, ci95, per_seed}` form
  of final_eval.json and the eval__*.json files;
- `mean_and_band`: the same interval per evaluation point of [seeds, points] learning curves;
- `bootstrap_band`: a percentile-bootstrap interval of the mean per evaluation point (it stays inside
  the values' range: the report's learning-curve bands);
- `paired_stats` and `ci_verdict`: differences of two policies on the same episodes, and where
  their interval lies against 0;
- `normal_mean_ci`: mean ± 95% normal-approximation half-width over hundreds of episodes;
- `iqm_interval` and `improvement_interval`: rliable's interquartile mean and probability of
  improvement with stratified-bootstrap CIs (rliable is optional and imported only here, lazily).

scipy is imported inside the functions that need it, so `import demaddpg.training` stays light.
"""

from __future__ import annotations

import contextlib

import numpy as np

CONFIDENCE_QUANTILE = 0.975
"""Upper quantile of a two-sided 95% interval."""
NORMAL_975 = 1.959964
"""Normal 97.5% quantile: with hundreds of episodes Student's t is indistinguishable from it."""


def t_half_width(std, n):
    """95% Student-t half-width of a mean of `n` values with sample standard deviation `std` (arrays broadcast)."""
    from scipy import stats

    return stats.t.ppf(CONFIDENCE_QUANTILE, n - 1) * std / np.sqrt(n)


def summary_stats(values) -> dict:
    """Mean and 95% Student-t confidence half-width (`None` with one value, and None for values that
    are not finite: the JSON stays strict)."""
    values = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(values)):  # e.g. the residual threat of an own env that reports none
        return {"mean": None, "ci95": None, "per_seed": [v if np.isfinite(v) else None for v in values.tolist()]}
    mean = float(values.mean())
    if values.size < 2:
        return {"mean": mean, "ci95": None, "per_seed": values.tolist()}
    half = float(t_half_width(values.std(ddof=1), values.size))
    return {"mean": mean, "ci95": half, "per_seed": values.tolist()}


def mean_and_band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """[S, P] -> mean [P] and 95% Student-t half-width [P] over seeds (None with one seed; NaN values
    are left out, and a point with fewer than two values has a NaN half-width)."""
    mean = np.nanmean(values, axis=0)
    n = np.sum(np.isfinite(values), axis=0)
    if values.shape[0] < 2:
        return mean, None
    with np.errstate(invalid="ignore", divide="ignore"):
        half = t_half_width(np.nanstd(values, axis=0, ddof=1), n)
    return mean, np.where(n >= 2, half, np.nan)


def bootstrap_band(values: np.ndarray, reps: int = 2000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """[S, P] -> (low [P], high [P]): 95% percentile-bootstrap interval of the mean over seeds at each
    point, the seeds resampled with replacement (`reps` times, NumPy generator seeded with `seed`;
    NaN values left out, NaN bounds where a point has fewer than two values). The mean of a resample
    lies between the smallest and the largest value, so the band never leaves the values' range
    (returns that are all <= 0 give a band <= 0, where a Student-t band of two seeds reaches far past)."""
    import warnings

    values = np.asarray(values, dtype=np.float64)
    index = np.random.default_rng(seed).integers(0, values.shape[0], size=(reps, values.shape[0]))
    with warnings.catch_warnings():  # resamples of a point's NaN values only
        warnings.simplefilter("ignore", RuntimeWarning)
        low, high = np.nanpercentile(np.nanmean(values[index], axis=1), [2.5, 97.5], axis=0)
    enough = np.sum(np.isfinite(values), axis=0) >= 2
    return np.where(enough, low, np.nan), np.where(enough, high, np.nan)


def paired_stats(x, y) -> dict:
    """`summary_stats` of x − y per seed: two policies (or experiments) on the same evaluation episodes."""
    return summary_stats(np.asarray(x, dtype=np.float64) - np.asarray(y, dtype=np.float64))


def ci_verdict(difference: dict) -> str:
    """Where a paired difference's 95% CI (a `summary_stats` dict) lies: above 0, below 0, or across it."""
    mean, half = difference["mean"], difference["ci95"]
    if mean is None or half is None:
        return "n/a (one seed)"
    return "above" if mean - half > 0 else "below" if mean + half < 0 else "overlaps 0"


def normal_mean_ci(values) -> tuple[float, float]:
    """Mean and half-width of its 95% normal-approximation confidence interval over episodes (NaN with one)."""
    values = np.asarray(values, np.float64)
    half = NORMAL_975 * values.std(ddof=1) / np.sqrt(len(values)) if len(values) > 1 else float("nan")
    return float(values.mean()), float(half)


def rliable_modules():
    """(rliable.library, rliable.metrics), or a ValueError saying how to install them."""
    try:
        from rliable import library, metrics
    except ImportError as error:
        raise ValueError("the IQM and the probability of improvement need rliable: "
                         "pip install 'demaddpg[report]'") from error
    return library, metrics


@contextlib.contextmanager
def seeded_numpy_global(seed: int):
    """NumPy's global RNG seeded with `seed` inside, restored after.

    rliable's stratified bootstraps draw their resampling indices with `np.random.choice` whatever
    `random_state` they are given (rliable 1.2), so only the global seed makes an interval reproducible.
    """
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(saved)


def iqm_interval(scores: np.ndarray, reps: int, seed: int) -> tuple[float, float, float]:
    """Interquartile mean of `scores` ([n] seeds, one task) and its 95% stratified-bootstrap CI -> (iqm, low, high)."""
    library, metrics = rliable_modules()
    with seeded_numpy_global(seed):
        point, interval = library.get_interval_estimates(
            {"x": scores[:, None]}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps)
    return float(point["x"][0]), float(interval["x"][0, 0]), float(interval["x"][1, 0])


def improvement_interval(x: np.ndarray, y: np.ndarray, reps: int, seed: int) -> tuple[float, float, float]:
    """P(X > Y) of per-seed scores x [n] and y [m] on one task (Mann–Whitney), with its 95% bootstrap CI."""
    library, metrics = rliable_modules()
    with seeded_numpy_global(seed):
        point, interval = library.get_interval_estimates(
            {"x,y": (x[:, None], y[:, None])}, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]),
            reps=reps)
    return float(point["x,y"][0]), float(interval["x,y"][0, 0]), float(interval["x,y"][1, 0])


__all__ = ["bootstrap_band", "ci_verdict", "improvement_interval", "iqm_interval", "mean_and_band", "normal_mean_ci",
           "paired_stats", "rliable_modules", "seeded_numpy_global", "summary_stats", "t_half_width"]

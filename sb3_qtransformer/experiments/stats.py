"""Statistics across seeds and tasks with rliable (Agarwal et al., 2021): the interquartile mean (IQM) and
stratified-bootstrap 95% confidence intervals. The spread convention of every table in the docs."""

import warnings

import numpy as np

BOOTSTRAP_REPS = 2_000
BOOTSTRAP_SEED = 0  # fixed, so that a table redrawn from the same data gives the same intervals


def iqm_interval(scores: dict[str, np.ndarray]) -> dict[str, tuple[float, float, float]]:
    """IQM and its 95% stratified-bootstrap interval per algorithm.

    :param scores: algorithm -> array (runs, tasks) of a score in [0, 1] (one column for one task)
    :return: algorithm -> (IQM, lower, upper)
    """
    from rliable import library as rly
    from rliable import metrics

    arrays = {name: np.asarray(values, dtype=float).reshape(len(values), -1) for name, values in scores.items()}
    state = np.random.get_state()  # arch's bootstrap also draws from numpy's global generator: seed it, then restore
    np.random.seed(BOOTSTRAP_SEED)
    try:
        with warnings.catch_warnings():  # arch's notice that a RandomState will give way to a Generator
            warnings.simplefilter("ignore", FutureWarning)
            points, intervals = rly.get_interval_estimates(
                arrays,
                lambda x: np.array([metrics.aggregate_iqm(x)]),
                reps=BOOTSTRAP_REPS,
                random_state=np.random.RandomState(BOOTSTRAP_SEED),
            )
    finally:
        np.random.set_state(state)
    return {n: (float(points[n][0]), float(intervals[n][0, 0]), float(intervals[n][1, 0])) for n in arrays}


def format_interval(value: tuple[float, float, float] | None, n: int | None = None) -> str:
    """``0.90 [0.80, 1.00]`` (with `` (n)`` runs when given), or ``-`` for no runs."""
    if value is None:
        return "-"
    iqm, low, high = value
    return f"{iqm:.2f} [{low:.2f}, {high:.2f}]" + (f" ({n})" if n is not None else "")

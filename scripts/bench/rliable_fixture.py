#!/usr/bin/env python3
"""Writes tests/fixtures/rliable/scores.json: rliable's numbers on a fixed small score matrix, which
tests/suite/stats_rliable.rs matches with the Rust statistics of `coordigraph table --stats` (docs/statistics.md).

Run it with scripts/bench/rliable-fixture.sh (the bench venv of scripts/bench/setup-python.sh, plus rliable).

Deterministic numbers (matched to 1e-9): the aggregate IQM (rliable.metrics.aggregate_iqm, runs and tasks pooled),
the per-task IQM (scipy.stats.trim_mean(x, 0.25)) and median, the score distribution (performance profile) at a
few thresholds, and the probability of improvement, per task and averaged over tasks
(rliable.metrics.probability_of_improvement). The bootstrap intervals (rliable.library.get_interval_estimates,
percentile, stratified within tasks) come from numpy's random stream, which Rust does not reproduce: the test
compares them only loosely, as a check that the resampling scheme is the same.

Usage: rliable_fixture.py OUT.json
"""

import json
import os
import sys
import tempfile
import warnings

import numpy as np
import rliable
import scipy
import scipy.stats
from rliable import library as rly
from rliable import metrics

# Runs × tasks. 5, 6 and 5 runs (not multiples of 4, so trim_mean's ⌊n/4⌋ cut matters), ties within and across
# algorithms, and C equal to A on task 0 (rliable's array_equal special case).
SCORES = {
    "A": [
        [1.20, 0.80, 0.15],
        [0.35, 0.80, 1.60],
        [0.90, 1.05, 1.10],
        [1.20, 0.40, 0.70],
        [2.10, 0.95, 0.70],
    ],
    "B": [
        [0.90, 0.80, 0.50],
        [1.00, 0.55, 0.95],
        [0.35, 0.30, 1.25],
        [1.45, 1.10, 0.20],
        [0.60, 0.65, 0.70],
        [1.20, 0.80, 0.85],
    ],
    "C": [
        [1.20, 0.10, 2.40],
        [0.35, 1.90, 0.05],
        [0.90, 0.80, 0.70],
        [1.20, 0.80, 1.30],
        [2.10, 0.60, 0.90],
    ],
}
TAUS = [0.0, 0.35, 0.7, 0.8, 1.0, 1.2, 2.0, 2.5]
PAIRS = [("A", "B"), ("A", "C"), ("B", "C"), ("B", "A")]
REPS = 10_000


def main(out):
    # arch warns that `random_state` is deprecated; rliable 1.2.0 passes it.
    warnings.simplefilter("ignore", FutureWarning)
    scores = {k: np.array(v, dtype=np.float64) for k, v in SCORES.items()}
    fixture = {
        "generator": "scripts/bench/rliable_fixture.py",
        "versions": {"rliable": getattr(rliable, "__version__", "1.2.0"), "scipy": scipy.__version__,
                     "numpy": np.__version__},
        "scores": SCORES,
        "taus": TAUS,
        "aggregate_iqm": {k: float(metrics.aggregate_iqm(v)) for k, v in scores.items()},
        "task_iqm": {k: [float(x) for x in scipy.stats.trim_mean(v, 0.25, axis=0)] for k, v in scores.items()},
        "task_median": {k: [float(x) for x in np.median(v, axis=0)] for k, v in scores.items()},
        "score_distribution": {k: [float(x) for x in rly.score_distributions(v, TAUS)] for k, v in scores.items()},
        "probability_of_improvement": [],
        "bootstrap_reps": REPS,
    }
    for a, b in PAIRS:
        x, y = scores[a], scores[b]
        per_task = [float(metrics.probability_of_improvement(x[:, [t]], y[:, [t]])) for t in range(x.shape[1])]
        fixture["probability_of_improvement"].append(
            {"a": a, "b": b, "p": float(metrics.probability_of_improvement(x, y)), "task_p": per_task})

    # Random: informational, compared loosely.
    _, iqm_ci = rly.get_interval_estimates(
        scores, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=REPS, random_state=np.random.RandomState(0))
    fixture["aggregate_iqm_ci"] = {k: [float(v[0][0]), float(v[1][0])] for k, v in iqm_ci.items()}
    pairs = {f"{a},{b}": (scores[a], scores[b]) for a, b in PAIRS}
    _, poi_ci = rly.get_interval_estimates(
        pairs, metrics.probability_of_improvement, reps=REPS, random_state=np.random.RandomState(0))
    for entry in fixture["probability_of_improvement"]:
        ci = poi_ci[f"{entry['a']},{entry['b']}"]
        entry["ci"] = [float(x) for x in np.asarray(ci).ravel()]

    text = json.dumps(fixture, indent=2) + "\n"
    directory = os.path.dirname(os.path.abspath(out))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".rliable-fixture.")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(tmp, 0o644)
    os.replace(tmp, out)
    print(f"wrote {out}")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])

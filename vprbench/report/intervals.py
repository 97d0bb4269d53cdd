"""Bootstrap intervals for the report: how sure is a mean AUC, and is a difference real?

A cell's AUC comes from its queries (the run folder keeps each query's outcome under
``predictions/``), and a learned method's from its training seed. The report resamples both:

* **queries** (the run folder's ``predictions/`` files): each bootstrap draw gives every query
  of a dataset a count (multinomial, as a
  resample with replacement); where every condition pair of the dataset has the same number of
  queries — aligned traversals, query ``i`` is place ``i`` — the same counts are used for every
  pair, so a draw resamples *places*. The AUC under counts is
  :func:`vprbench.scoring.metrics.bootstrap_auc` (exact, no re-matching);
* **seeds**: each draw also resamples the method's replicates (runs × seeds) with replacement.

The 95 % interval is the 2.5–97.5 percentile of the draws of the mean over replicates of the mean
AUC over pairs (:func:`mean_auc_interval`). A **paired difference** between two methods on one
dataset (:func:`paired_difference`) uses the *same* query counts for both in every draw (their
replicates are resampled independently), and is "within noise" when its interval contains 0.

Counts are drawn from a generator seeded by the dataset's name and :data:`SEED`, so a report is
reproducible and every method of a dataset sees the same draws.
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from vprbench.scoring.metrics import bootstrap_auc
from vprbench.store.consistency import outcome_of
from vprbench.store.run_reader import RunSet

#: Bootstrap draws per interval, and the seed of the query counts.
DRAWS, SEED = 1000, 0
LEVEL = 0.95


@dataclass
class Interval:
    """A point estimate with its bootstrap interval."""

    estimate: float
    low: float
    high: float
    replicates: int

    @property
    def contains_zero(self) -> bool:
        return bool(self.low <= 0.0 <= self.high)


class Bootstrap:
    """Draws of mean AUC per (dataset, method) for one matcher, computed once and reused
    (:func:`bootstrap_for` keeps one per report and matcher)."""

    def __init__(self, rs: RunSet, matcher: str, draws: int = DRAWS) -> None:
        self.rs, self.matcher, self.draws = rs, matcher, draws
        self._weights: dict[tuple[str, str, int], np.ndarray] = {}
        self._cache: dict[tuple[str, str], np.ndarray | None] = {}
        #: (dataset, method) → why it has no interval (a per-query file missing).
        self.unavailable: dict[tuple[str, str], str] = {}

    def _counts(self, dataset: str, pair: str, n: int, shared: bool) -> np.ndarray:
        # n in the key: merged runs of one dataset may hold different numbers of queries
        key = (dataset, "" if shared else pair, n)
        if key not in self._weights:
            rng = np.random.default_rng([SEED, zlib.crc32(f"{dataset}/{key[1]}".encode())])
            self._weights[key] = rng.multinomial(n, np.full(n, 1.0 / n), size=self.draws)
        return self._weights[key]

    def replicate_draws(self, dataset: str, method: str) -> np.ndarray | None:
        """``(R, B)``: per replicate (run × seed), ``B`` draws of its mean AUC over pairs; ``None``
        if a replicate lacks a per-query file (runs written before they existed) or an AUC is n/a."""
        key = (dataset, method)
        if key in self._cache:
            return self._cache[key]
        m = self.rs.metrics
        rows = m[(m["dataset"] == dataset) & (m["method"] == method) & (m["matcher"] == self.matcher)]
        out = None
        if not rows.empty and (rows["status"] == "ok").all():
            sizes = m[(m["dataset"] == dataset) & (m["matcher"] == self.matcher)].groupby("pair")["n_queries"].first()
            shared = sizes.nunique() == 1
            reps = []
            for _, rep in rows.groupby(["run_id", "seed"], sort=False):
                per_pair = []
                for r in rep.itertuples():
                    path = self.rs.run(r.run_id).predictions_path(dataset, r.base_method, r.ref_condition,
                                                                  r.query_condition, r.seed)
                    outcome = outcome_of(path, self.matcher)
                    if outcome is None:
                        self.unavailable[key] = (f"{path} is missing" if not path.is_file() else
                                                 f"{path} has no {self.matcher} rows")
                        self._cache[key] = None
                        return None
                    w = self._counts(dataset, r.pair, len(outcome.best_ref), shared)
                    per_pair.append(bootstrap_auc(outcome, w))
                reps.append(np.mean(per_pair, axis=0))
            out = np.vstack(reps)
        self._cache[key] = out
        return out

    def _resample_replicates(self, draws: np.ndarray, salt: str) -> np.ndarray:
        """``(B,)`` draws of the mean over replicates, the replicates resampled in each draw."""
        r, b = draws.shape
        if r == 1:
            return draws[0]
        rng = np.random.default_rng([SEED, zlib.crc32(salt.encode())])
        pick = rng.integers(0, r, size=(b, r))
        return draws[pick, np.arange(b)[:, None]].mean(axis=1)

    def mean_auc_interval(self, dataset: str, method: str, estimate: float) -> Interval | None:
        """95 % interval of the method's mean AUC over pairs (and replicates) on ``dataset``."""
        draws = self.replicate_draws(dataset, method)
        if draws is None:
            return None
        samples = self._resample_replicates(draws, f"{dataset}/{method}")
        lo, hi = np.nanpercentile(samples, [50 * (1 - LEVEL), 50 * (1 + LEVEL)])
        return Interval(float(estimate), float(lo), float(hi), len(draws))

    def paired_difference(self, dataset: str, method: str, against: str) -> Interval | None:
        """``method − against``: mean AUC difference with its 95 % interval (same query draws)."""
        a, b = self.replicate_draws(dataset, method), self.replicate_draws(dataset, against)
        if a is None or b is None:
            return None
        diff = self._resample_replicates(a, f"{dataset}/{method}") - \
            self._resample_replicates(b, f"{dataset}/{against}")
        lo, hi = np.nanpercentile(diff, [50 * (1 - LEVEL), 50 * (1 + LEVEL)])
        estimate = float(np.nanmean(self._stored_means(dataset, method)) - np.nanmean(self._stored_means(dataset, against)))
        return Interval(estimate, float(lo), float(hi), min(len(a), len(b)))

    def _stored_means(self, dataset: str, method: str) -> np.ndarray:
        m = self.rs.metrics
        rows = m[(m["dataset"] == dataset) & (m["method"] == method) & (m["matcher"] == self.matcher)]
        return rows.groupby(["run_id", "seed"], sort=False)["auc"].mean().to_numpy()


def bootstrap_for(rs: RunSet, matcher: str) -> Bootstrap:
    """The :class:`Bootstrap` of ``rs`` for ``matcher``, shared by every table of one report."""
    key = ("bootstrap", matcher)
    if key not in rs.derived:
        rs.derived[key] = Bootstrap(rs, matcher)
    return rs.derived[key]

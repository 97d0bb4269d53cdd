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
reproducible and every method of a dataset sees the same draws — and so does every matcher, which
makes :func:`matcher_difference` (one matcher against another on the same descriptors, the method ×
matcher grid) a paired comparison too. The same draws give R@1's interval
(:func:`~vprbench.scoring.metrics.bootstrap_recall_at_1`, :func:`measure_interval`).
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from vprbench.scoring.metrics import bootstrap_auc, bootstrap_recall_at_1
from vprbench.store.consistency import outcome_of
from vprbench.store.run_tables import DEFAULT as RECALL_OVER_DEFAULT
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
    """Draws of mean AUC (and R@1) per (dataset, method) for one matcher, computed once and reused
    (:func:`bootstrap_for` keeps one per report and matcher)."""

    def __init__(self, rs: RunSet, matcher: str, draws: int = DRAWS) -> None:
        self.rs, self.matcher, self.draws = rs, matcher, draws
        self._weights: dict[tuple[str, str, int], np.ndarray] = {}
        self._cache: dict[tuple[str, str], np.ndarray | None] = {}
        #: (dataset, method) → the R@1 draws beside the AUC's, and the (run_id, seed) of each replicate row.
        self._recall: dict[tuple[str, str], np.ndarray] = {}
        self.replicates: dict[tuple[str, str], list[tuple[str, str]]] = {}
        #: (dataset, method) → why it has no interval (a per-query file missing).
        self.unavailable: dict[tuple[str, str], str] = {}

    def _counts(self, dataset: str, pair: str, n: int, shared: bool) -> np.ndarray:
        # n in the key: merged runs of one dataset may hold different numbers of queries
        key = (dataset, "" if shared else pair, n)
        if key not in self._weights:
            rng = np.random.default_rng([SEED, zlib.crc32(f"{dataset}/{key[1]}".encode())])
            # as float64 once: every bootstrap of the cell's methods and matchers reads them so
            self._weights[key] = rng.multinomial(n, np.full(n, 1.0 / n), size=self.draws).astype(np.float64)
        return self._weights[key]

    def replicate_draws(self, dataset: str, method: str, measure: str = "auc") -> np.ndarray | None:
        """``(R, B)``: per replicate (run × seed, in the order of :attr:`replicates`), ``B`` draws of
        its mean ``measure`` (``auc`` or ``r_at_1``) over pairs; ``None`` if a replicate lacks a
        per-query file (runs written before they existed) or an AUC is n/a."""
        key = (dataset, method)
        if key in self._cache:
            return self._cache[key] if measure == "auc" or self._cache[key] is None else self._recall[key]
        m = self.rs.metrics
        rows = m[(m["dataset"] == dataset) & (m["method"] == method) & (m["matcher"] == self.matcher)]
        out = None
        if not rows.empty and (rows["status"] == "ok").all():
            sizes = m[(m["dataset"] == dataset) & (m["matcher"] == self.matcher)].groupby("pair")["n_queries"].first()
            shared = sizes.nunique() == 1
            reps, recalls = [], []
            for rep_key, rep in rows.groupby(["run_id", "seed"], sort=False):
                per_pair, per_pair_r1 = [], []
                for r in rep.itertuples():
                    path = self.rs.run(r.run_id).predictions_path(dataset, r.base_method, r.ref_condition,
                                                                  r.query_condition, r.seed)
                    outcome = outcome_of(path, self.matcher)
                    if outcome is None:
                        self.unavailable[key] = (f"{path} is missing" if not path.is_file() else
                                                 f"{path} has no {self.matcher} rows")
                        self._cache[key] = None
                        self.replicates.pop(key, None)
                        return None
                    w = self._counts(dataset, r.pair, len(outcome.best_ref), shared)
                    per_pair.append(bootstrap_auc(outcome, w))
                    over = getattr(r, "recall_over", None)
                    per_pair_r1.append(bootstrap_recall_at_1(outcome, w, over if isinstance(over, str) and over
                                                             else RECALL_OVER_DEFAULT))
                reps.append(np.mean(per_pair, axis=0))
                recalls.append(np.mean(per_pair_r1, axis=0))
                self.replicates.setdefault(key, []).append(tuple(rep_key))
            out = np.vstack(reps)
            self._recall[key] = np.vstack(recalls)
        self._cache[key] = out
        return self.replicate_draws(dataset, method, measure)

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


def measure_interval(rs: RunSet, dataset: str, method: str, matcher: str, estimate: float,
                     measure: str = "auc") -> Interval | None:
    """95 % interval of one method × matcher's mean ``measure`` (``auc``: the same interval as
    :meth:`Bootstrap.mean_auc_interval`, draw for draw; ``r_at_1``: R@1 under the same query
    counts and replicate picks)."""
    boot = bootstrap_for(rs, matcher)
    draws = boot.replicate_draws(dataset, method, measure)
    if draws is None:
        return None
    samples = boot._resample_replicates(draws, f"{dataset}/{method}")
    lo, hi = np.nanpercentile(samples, [50 * (1 - LEVEL), 50 * (1 + LEVEL)])
    return Interval(float(estimate), float(lo), float(hi), len(draws))


def matcher_difference(rs: RunSet, dataset: str, method: str, matcher: str, against: str, estimate: float,
                       measure: str = "auc") -> Interval | None:
    """``matcher − against`` on the same descriptors: the paired 95 % interval of the difference in
    mean ``measure`` of one method. Paired twice over: both matchers see the same query counts in
    every draw (they are seeded by dataset and pair, not matcher), and each replicate (run × seed)
    is differenced with itself before the replicates are resampled. ``estimate``: the caller's
    mean of the per-row differences. ``None`` where either side has no draws."""
    a, b = bootstrap_for(rs, matcher), bootstrap_for(rs, against)
    da, db = a.replicate_draws(dataset, method, measure), b.replicate_draws(dataset, method, measure)
    if da is None or db is None:
        return None
    ka, kb = a.replicates[(dataset, method)], b.replicates[(dataset, method)]
    common = [k for k in ka if k in set(kb)]
    if not common:
        return None
    diff = da[[ka.index(k) for k in common]] - db[[kb.index(k) for k in common]]
    samples = a._resample_replicates(diff, f"{dataset}/{method}/{matcher}-{against}")
    lo, hi = np.nanpercentile(samples, [50 * (1 - LEVEL), 50 * (1 + LEVEL)])
    return Interval(float(estimate), float(lo), float(hi), len(common))

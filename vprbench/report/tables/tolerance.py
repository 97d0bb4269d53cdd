"""Tolerance curves: AUC and R@1 of every cell at every tolerance from 0 to the run's own, from the
stored per-query predictions (``predictions/…csv``: each query's best reference and confidence) —
nothing is matched again.

Only ground truth that a tolerance defines has a curve: ``aligned`` (query ``q`` matches references
within ``t`` frames of ``q``, :meth:`~vprbench.scoring.ground_truth.GroundTruth.aligned`) and
``positions``/``utm`` (references within ``t`` metres, :meth:`~vprbench.scoring.ground_truth.GroundTruth.from_positions`;
the test frames' positions are those the run stored, ``positions/<dataset>/<condition>.npy``,
:func:`~vprbench.store.positions.read_positions` — never the dataset; a run folder without them, or with
a damaged one, gets a note instead). Ground truth listed per query (VPR-Bench, VPR_Tutorial matrices, with their
soft references) has no tolerance to vary. The definitions are the metrics' own:

* **AUC at t**: :func:`~vprbench.scoring.metrics.bootstrap_auc` with unit weights (equal to
  ``auc(pr_curve(…))``) of the outcome under the ground truth at ``t`` — its recall divides by the
  queries that have a true match within ``t``.
* **R@1 at t**: the queries whose best reference is within ``t``, divided by the run's own recall
  denominator at the run's tolerance (``recall_over``: ``matchable``, the queries with a true match
  at the run's tolerance; ``all``, every query). The denominator stays fixed so that R@1 never falls
  as ``t`` grows; at the run's tolerance it is ``metrics.csv``'s ``r_at_1``.

Tolerances: every frame ``0 … T``; in metres ``0 … R`` in steps of :func:`metre_step` (and ``R``).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from vprbench.report.tables.common import Table, fmt_cell
from vprbench.scoring.metrics import QueryOutcome, bootstrap_auc
from vprbench.store.consistency import outcome_of
from vprbench.store.run_format import PREDICTION_COLUMNS
from vprbench.store.positions import read_positions
from vprbench.store.protocol import protocol_of
from vprbench.store.run_reader import Run, RunSet

COLUMNS = ["dataset", "method", "matcher", "ref_condition", "query_condition", "tolerance", "tolerance_unit",
           "auc", "r_at_1", "n_queries_with_match", "run_id", "seed"]
#: Most points a curve in metres has.
MAX_POINTS = 13


def metre_step(radius: float) -> float:
    """The smallest of 0.1, 0.2, 0.25, 0.5, 1, 2, 2.5, 5, 10, … m that gives at most :data:`MAX_POINTS` − 1 steps."""
    for exp in range(-1, 6):
        for base in (1.0, 2.0, 2.5, 5.0):
            step = base * 10.0 ** exp
            if radius / step <= MAX_POINTS - 1:
                return step
    return radius


def tolerances(tolerance: float, unit: str) -> np.ndarray:
    """``(T,)`` float64 tolerances from 0 to ``tolerance`` (included) in ``unit`` (``frames`` or ``m``)."""
    if unit == "frames":
        return np.arange(0, int(tolerance) + 1, dtype=np.float64)
    step = metre_step(float(tolerance))
    steps = np.round(np.arange(0.0, float(tolerance) + 1e-9, step), 9)
    return steps if np.isclose(steps[-1], tolerance) else np.r_[steps, float(tolerance)]


def cell_curve(outcome: QueryOutcome, offset: np.ndarray, nearest: np.ndarray, steps: np.ndarray,
               own: float, recall_over: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """AUC, R@1 and queries with a match at each of ``steps`` for one matcher's ``outcome`` (``Q`` queries).

    Args:
        offset: ``(Q,)`` distance of each query's best reference from it (frames or metres; any value
            where the query is unscored).
        nearest: ``(Q,)`` distance of each query's nearest reference (its has-a-match threshold).
        own: the run's tolerance (R@1's denominator is fixed there, see the module docstring).

    Returns:
        ``(auc, r_at_1, n_with_match)``, each ``(len(steps),)``; AUC NaN where no query has a match.
    """
    scored = outcome.best_ref >= 0
    ones = np.ones((1, len(scored)))
    denominator = int((nearest <= own).sum()) if recall_over == "matchable" else len(scored)
    aucs, r1, n_pos = [], [], []
    for t in steps:
        correct = scored & (offset <= t)
        has = nearest <= t
        aucs.append(float(bootstrap_auc(QueryOutcome(outcome.best_ref, outcome.confidence, correct, has), ones)[0]))
        r1.append(float(correct.sum() / denominator) if denominator else np.nan)
        n_pos.append(int(has.sum()))
    return np.array(aucs), np.array(r1), np.array(n_pos)


def _geometry(rs: RunSet, run: Run, dataset: str, kind: str, ref: str, query: str):
    """``((ref_positions, query_positions), "")`` of the test frames (``(N, D)`` metres, as the run
    stored them), ``(None, "")`` for aligned ground truth, or ``(None, why)`` where the run folder lacks
    them or one is damaged (read once per report, kept in ``rs.derived``)."""
    if kind == "aligned":
        return None, ""
    out = []
    for condition in (ref, query):
        key = ("positions", run.run_id, dataset, condition)
        if key not in rs.derived:
            rs.derived[key] = read_positions(run.path, dataset, condition, run.record)
        positions, why = rs.derived[key]
        if positions is None:
            return None, why
        out.append(positions)
    return tuple(out), ""


def _predictions(path) -> pd.DataFrame:
    """A cell's ``predictions/`` file, numbers only: the reader checked every one of the run's files as
    it loaded the run (:func:`~vprbench.store.consistency.check_auc_against_predictions`)."""
    return pd.read_csv(path, usecols=lambda c: c in PREDICTION_COLUMNS, dtype={"matcher": str},
                       na_values=[""], keep_default_na=False)


def nearest_distance(ref: np.ndarray, query: np.ndarray) -> np.ndarray:
    """``(Q,)`` distance from each query position to its nearest reference (``(N, D)`` positions;
    along a route, ``D = 1``, by a sorted search, else by a k-d tree)."""
    if ref.shape[1] == 1:
        line = np.sort(ref[:, 0])
        at = np.clip(np.searchsorted(line, query[:, 0]), 1, len(line) - 1) if len(line) > 1 else np.zeros(len(query), int)
        return np.minimum(np.abs(line[at] - query[:, 0]), np.abs(line[np.maximum(at - 1, 0)] - query[:, 0]))
    from scipy.spatial import cKDTree  # here: SciPy loads only for 2-D/3-D positions

    return cKDTree(ref).query(query)[0]


def tolerance_data(rs: RunSet) -> tuple[pd.DataFrame, list[str]]:
    """Every cell's curve as rows of :data:`COLUMNS`, and notes (datasets without one, and why)."""
    rows, notes = [], []
    cells = rs.metrics[rs.metrics["status"] == "ok"].drop_duplicates(
        ["run_id", "dataset", "base_method", "seed", "ref_condition", "query_condition"])
    for r in cells.itertuples():
        run = rs.run(r.run_id)
        entry = protocol_of(run.record).get(r.dataset) or {}
        kind, own, unit = entry.get("ground_truth"), entry.get("tolerance"), entry.get("tolerance_unit")
        if kind not in ("aligned", "positions", "utm") or own is None:
            continue
        path = run.predictions_path(r.dataset, r.base_method, r.ref_condition, r.query_condition, r.seed)
        geometry = _geometry(rs, run, r.dataset, kind, r.ref_condition, r.query_condition)
        if geometry[1]:
            notes.append(f"no tolerance curve on {r.dataset} (run {r.run_id}): {geometry[1]}")
            continue
        if not path.is_file():
            continue
        frame = _predictions(path)
        steps = tolerances(float(own), unit)
        nearest_all = None if kind == "aligned" else nearest_distance(*geometry[0])
        for matcher in dict.fromkeys(frame["matcher"]):
            outcome = outcome_of(frame, matcher)
            q = np.sort(frame.loc[frame["matcher"] == matcher, "query"].to_numpy(dtype=np.int64))
            best = np.maximum(outcome.best_ref, 0)
            if kind == "aligned":
                offset, nearest = np.abs(best - q).astype(np.float64), np.zeros(len(q))
            else:
                ref_pos, query_pos = geometry[0]
                offset = np.linalg.norm(ref_pos[best] - query_pos[q], axis=1)
                nearest = nearest_all[q]
            auc, r1, n_pos = cell_curve(outcome, offset, nearest, steps, float(own), str(entry.get("recall_over")))
            rows.append(pd.DataFrame({
                "dataset": r.dataset, "method": r.method, "matcher": matcher, "ref_condition": r.ref_condition,
                "query_condition": r.query_condition, "tolerance": steps, "tolerance_unit": unit, "auc": auc,
                "r_at_1": r1, "n_queries_with_match": n_pos, "run_id": r.run_id, "seed": r.seed}))
    data = pd.concat(rows, ignore_index=True) if rows else pd.DataFrame(columns=COLUMNS)
    return data, list(dict.fromkeys(notes))


#: Most tolerances per dataset the page's table shows (the CSV has them all).
SHOWN = 5


def _shown_steps(data: pd.DataFrame) -> set[tuple[str, float]]:
    """``(dataset, tolerance)`` of the table's columns: :data:`SHOWN` tolerances spread from 0 to the run's own."""
    out = set()
    for dataset, steps in data.groupby("dataset", sort=False)["tolerance"]:
        steps = np.unique(steps.to_numpy())
        pick = np.unique(np.round(np.linspace(0, len(steps) - 1, min(SHOWN, len(steps)))).astype(int))
        out |= {(dataset, float(t)) for t in steps[pick]}
    return out


def tolerance_table(rs: RunSet) -> Table | None:
    """``tables/tolerance.csv`` (every cell and tolerance) shown as mean AUC / R@1 over condition pairs
    per method × matcher (rows) and tolerance (columns); ``None`` where no dataset has a curve."""
    data, notes = tolerance_data(rs)
    if data.empty and not notes:
        return None
    mean = data.groupby(["dataset", "matcher", "method", "tolerance", "tolerance_unit"], sort=False)[["auc", "r_at_1"]].mean()
    shown = _shown_steps(data)
    mean = mean[[(d, t) in shown for d, _, _, t, _ in mean.index]]
    columns = list(dict.fromkeys(f"{d} {t:g} {u}" for (d, _, _, t, u) in mean.index))
    index = list(dict.fromkeys(f"{rs.labels.get(m, m)} — {rs.matcher_title(k)}" for m, k in zip(data["method"], data["matcher"])))
    display = pd.DataFrame("", index=index, columns=columns, dtype=object)
    for (d, k, m, t, u), v in mean.iterrows():
        display.at[f"{rs.labels.get(m, m)} — {rs.matcher_title(k)}", f"{d} {t:g} {u}"] = (
            f"{fmt_cell(v.auc, 0, 1, False)} / {fmt_cell(v.r_at_1, 0, 1, False)}")
    best = pd.DataFrame(False, index=display.index, columns=display.columns)
    notes = ["AUC / R@1 at tolerances from 0 to the run's own (mean over condition pairs; every tolerance, cell and "
             "pair in tables/tolerance.csv), from the stored predictions; the last column of a dataset is the run's own tolerance, where the values are metrics.csv's. AUC at t: the PR "
             "curve under the ground truth at t (its recall over the queries with a true match within t). R@1 at t: "
             "queries whose best reference is within t, over the run's own denominator at its own tolerance "
             "(recall_over), so it never falls as t grows. Aligned and position ground truth only (no soft "
             "references).", *notes]
    return Table("tolerance", "AUC / R@1 against the ground-truth tolerance", display, best, data[COLUMNS], notes)

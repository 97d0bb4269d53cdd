"""Tolerance curves: AUC and R@1 of every cell at every tolerance from 0 to the run's own, from the
stored per-query predictions (``predictions/…csv``: each query's best reference and confidence) —
nothing is matched again.

Only ground truth that a tolerance defines has a curve: ``aligned`` (query ``q`` matches references
within ``t`` frames of ``q``, :meth:`~vprbench.scoring.ground_truth.GroundTruth.aligned`) and
``positions``/``utm`` (references within ``t`` metres, :meth:`~vprbench.scoring.ground_truth.GroundTruth.from_positions`;
the frames' positions are read from the dataset, opened as ``run.json`` records it — a dataset not at
hand gets a note instead). Ground truth listed per query (VPR-Bench, VPR_Tutorial matrices, with their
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
from vprbench.store.consistency import outcome_of, read_predictions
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


def _geometry(run: Run, dataset: str, kind: str, ref: str, query: str, memo: dict):
    """``(ref_positions, query_positions)`` of the test frames (``None`` for aligned ground truth), or a reason."""
    if kind == "aligned":
        return None, None
    key = (run.run_id, dataset)
    if key not in memo:
        from vprbench.report.examples import open_recorded_dataset  # opens datasets only where positions are needed

        memo[key] = open_recorded_dataset(run, dataset)
    ds, why = memo[key]
    if ds is None:
        return None, why
    return tuple(np.asarray(ds.positions(c), dtype=np.float64)[ds.indices(c, "test")].reshape(
        len(ds.indices(c, "test")), -1) for c in (ref, query)), ""


def tolerance_data(rs: RunSet) -> tuple[pd.DataFrame, list[str]]:
    """Every cell's curve as rows of :data:`COLUMNS`, and notes (datasets without one, and why)."""
    from scipy.spatial import cKDTree  # here: SciPy loads only where a report draws these curves

    rows, notes, memo = [], [], {}
    cells = rs.metrics[rs.metrics["status"] == "ok"].drop_duplicates(
        ["run_id", "dataset", "base_method", "seed", "ref_condition", "query_condition"])
    for r in cells.itertuples():
        run = rs.run(r.run_id)
        entry = protocol_of(run.record).get(r.dataset) or {}
        kind, own, unit = entry.get("ground_truth"), entry.get("tolerance"), entry.get("tolerance_unit")
        if kind not in ("aligned", "positions", "utm") or own is None:
            continue
        path = run.predictions_path(r.dataset, r.base_method, r.ref_condition, r.query_condition, r.seed)
        geometry = _geometry(run, r.dataset, kind, r.ref_condition, r.query_condition, memo)
        if geometry[1]:
            notes.append(f"No tolerance curve on {r.dataset} (run {r.run_id}): {geometry[1]}.")
            continue
        if not path.is_file():
            continue
        frame = read_predictions(path)
        steps = tolerances(float(own), unit)
        for matcher in dict.fromkeys(frame["matcher"]):
            outcome = outcome_of(frame, matcher)
            q = np.sort(frame.loc[frame["matcher"] == matcher, "query"].to_numpy(dtype=np.int64))
            best = np.maximum(outcome.best_ref, 0)
            if kind == "aligned":
                offset, nearest = np.abs(best - q).astype(np.float64), np.zeros(len(q))
            else:
                ref_pos, query_pos = geometry[0]
                offset = np.linalg.norm(ref_pos[best] - query_pos[q], axis=1)
                nearest = cKDTree(ref_pos).query(query_pos[q])[0]
            auc, r1, n_pos = cell_curve(outcome, offset, nearest, steps, float(own), str(entry.get("recall_over")))
            rows.append(pd.DataFrame({
                "dataset": r.dataset, "method": r.method, "matcher": matcher, "ref_condition": r.ref_condition,
                "query_condition": r.query_condition, "tolerance": steps, "tolerance_unit": unit, "auc": auc,
                "r_at_1": r1, "n_queries_with_match": n_pos, "run_id": r.run_id, "seed": r.seed}))
    data = pd.concat(rows, ignore_index=True) if rows else pd.DataFrame(columns=COLUMNS)
    return data, list(dict.fromkeys(notes))


def tolerance_table(rs: RunSet) -> Table | None:
    """``tables/tolerance.csv`` (every cell and tolerance) shown as mean AUC / R@1 over condition pairs
    per method × matcher (rows) and tolerance (columns); ``None`` where no dataset has a curve."""
    data, notes = tolerance_data(rs)
    if data.empty and not notes:
        return None
    mean = data.groupby(["dataset", "matcher", "method", "tolerance", "tolerance_unit"], sort=False)[["auc", "r_at_1"]].mean()
    columns = list(dict.fromkeys(f"{d} {t:g} {u}" for d, t, u in zip(data["dataset"], data["tolerance"],
                                                                       data["tolerance_unit"])))
    index = list(dict.fromkeys(f"{rs.labels.get(m, m)} — {rs.matcher_title(k)}" for m, k in zip(data["method"], data["matcher"])))
    display = pd.DataFrame("", index=index, columns=columns, dtype=object)
    for (d, k, m, t, u), v in mean.iterrows():
        display.at[f"{rs.labels.get(m, m)} — {rs.matcher_title(k)}", f"{d} {t:g} {u}"] = (
            f"{fmt_cell(v.auc, 0, 1, False)} / {fmt_cell(v.r_at_1, 0, 1, False)}")
    best = pd.DataFrame(False, index=display.index, columns=display.columns)
    notes = ["AUC / R@1 at each tolerance (mean over condition pairs), from the stored predictions; the last "
             "column of a dataset is the run's own tolerance, where the values are metrics.csv's. AUC at t: the PR "
             "curve under the ground truth at t (its recall over the queries with a true match within t). R@1 at t: "
             "queries whose best reference is within t, over the run's own denominator at its own tolerance "
             "(recall_over), so it never falls as t grows. Aligned and position ground truth only (no soft "
             "references); every cell and pair in tables/tolerance.csv.", *notes]
    return Table("tolerance", "AUC / R@1 against the ground-truth tolerance", display, best, data[COLUMNS], notes)

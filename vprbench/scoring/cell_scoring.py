"""Score one (dataset, method, reference, query) cell with every registered matcher.

Every value in a matcher's row comes from that matcher: SeqSLAM gives one match per query, so its
row has R@1 (its match is correct) and no R@N for N > 1; the single-image row ranks references, so
it has R@N for every N of ``recall_at`` (always 1 and 5, :data:`~vprbench.scoring.metric_columns.DEFAULT_RECALL_AT`).
A row whose metrics cannot mean anything — the matcher scored no query, or no query has a
true match — gets NaN values, status ``n/a`` and a reason, never a number such as 0.000.

The matchers and metrics are those of :mod:`vprbench.scoring.registry` (built-ins first, then
plugins'); the options are one :class:`~vprbench.scoring.settings.CellSettings`. Timing is the
caller's: ``timer(stage)`` wraps each matcher (``seqslam``, ``single``; a plugin matcher counts in
``metrics``) and the metrics (the engine passes :func:`vprbench.stages.stage`).
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from vprbench.errors import ConfigError
from vprbench.scoring.distances import pairwise_distances
from vprbench.scoring.ground_truth import GroundTruth
from vprbench.scoring.matching import MatchResult, top_k
from vprbench.scoring.metric_columns import recall_column, recall_ns
from vprbench.scoring.metrics import PRCurve, pr_curve, recall_at_k
from vprbench.scoring.registry import Cell, MatcherSpec, matcher_specs, metric_specs
from vprbench.scoring.seqslam_window import in_window
from vprbench.scoring.settings import CellSettings, Timer, no_timer
from vprbench.scoring.soft_ground_truth import (dense_enhanced, has_soft, masked_distances, remask_seqslam,
                                                scored_ground_truth, streamed_enhanced, unscore_masked)

#: N_ref × N_query above which a cell is matched from the descriptors in bounded memory
#: (:mod:`vprbench.scoring.seqslam_tiled`, :mod:`vprbench.scoring.knn`) instead of a dense ``D``: the dense path
#: needs about 12 bytes per cell (``D`` and the top-k ranking), 300 MB here. Both paths give the
#: same bytes on CPU (the k-NN uses the dense blocked backend, not faiss, for that reason).
TILED_CELLS = 25_000_000
_DEFAULT = CellSettings()


def evaluate_cell(D: np.ndarray, gt: GroundTruth, settings: CellSettings = _DEFAULT, *,
                  skip: dict[str, str] | None = None, predictions: dict[str, MatchResult] | None = None,
                  timer: Timer = no_timer, descriptors: tuple[np.ndarray, np.ndarray, str] | None = None,
                  learned: dict[str, tuple[np.ndarray, np.ndarray]] | None = None
                  ) -> tuple[dict[str, dict[str, Any]], dict[str, PRCurve]]:
    """Metrics and PR curves of every registered matcher on ``D[ref, query]`` (``(n_ref, n_query)``,
    lower = more similar).

    Returns ``({matcher: metric dict}, {matcher: curve})``; each metric dict has ``status``
    (``ok`` or ``n/a``) and ``reason`` (why not, with the fix). A metric not defined for a
    matcher (``MetricSpec.matchers``) is NaN. ``settings.recall_at``: the recall@N values to report
    besides 1 and 5 (columns ``r_at_<N>``, single-image matching only). ``skip`` names matchers
    that do not apply to the dataset (e.g. SeqSLAM on unordered images) with the reason: they are
    not run, and their row is ``n/a`` with that reason. ``predictions``, where given, receives every
    run matcher's :class:`MatchResult` (per-query best reference and confidence, for the run folder).
    Each row records ``settings.recall_over``. Under ``settings.soft_ground_truth="mask"`` every
    matcher but SeqSLAM (single-image and every plugin matcher) gets ``D`` with each query's
    soft-only references at ``+inf``, SeqSLAM is searched again for those queries; no setting
    changes a cell without soft references. ``descriptors``: ``(ref, query, metric)``, the
    ``(N, D)`` descriptors ``D`` came from, which a sequence-descriptor matcher (``delta``,
    ``smooth``) transforms and compares itself; without them its row is ``n/a``. ``learned``: for
    a matcher learned on training descriptors (``seqnet``, :attr:`MatcherSpec.fit`), its
    ``(ref, query)`` sequence descriptors of this cell, made by the describe stage; without them
    its row is ``n/a``.
    """
    ns = recall_ns(settings.recall_at)
    skip = skip or {}
    gt = scored_ground_truth(gt, settings.soft_ground_truth)
    masking = settings.soft_ground_truth == "mask" and has_soft(gt)
    Dm = masked_distances(D, gt) if masking else D  # candidates of all but SeqSLAM: no soft-only reference
    specs = matcher_specs(settings.matchers)
    skip = {**_needs_descriptors(specs, descriptors), **_needs_training(specs, learned), **skip}
    results = {}
    for spec in specs:
        with timer(_stage_of(spec)):
            if spec.name in skip:
                results[spec.name] = _skipped(D.shape)
            elif spec.fit is not None:
                from vprbench.scoring.distances import pairwise_distances

                Ds = pairwise_distances(*learned[spec.name], spec.distance)
                results[spec.name] = _checked(spec, spec.fn(masked_distances(Ds, gt) if masking else Ds, settings, Dm),
                                              D.shape)
            elif spec.transform is not None:
                Ds = _sequence_distances(spec, descriptors, settings)
                results[spec.name] = _checked(spec, spec.fn(masked_distances(Ds, gt) if masking else Ds, settings),
                                              D.shape)
            else:
                results[spec.name] = _checked(spec, spec.fn(D if spec.name == "seqslam" else Dm, settings), D.shape)
    if masking:
        for spec in specs:
            if spec.name != "seqslam" and spec.name not in skip:
                with timer(_stage_of(spec)):
                    results[spec.name] = unscore_masked(results[spec.name], gt)
        if "seqslam" not in skip and "seqslam" in results:
            with timer("seqslam"):
                results["seqslam"] = remask_seqslam(results["seqslam"], gt, settings.matcher,
                                                    dense_enhanced(D, settings.matcher), D.shape[0],
                                                    settings.config_of("seqslam").window)
    with timer("single"):  # the top-N ranking belongs to single-image retrieval
        ranked = top_k(Dm, ns[-1])
    with timer("metrics"):
        return _score(results, ranked, gt, settings, ns, skip, predictions)


class NonFiniteDistances(ValueError):
    """A cell's distances have ``count`` NaN/inf values: its descriptors are broken."""

    def __init__(self, count: int) -> None:
        super().__init__(f"{count} NaN/inf distances")
        self.count = count


def score_cell(ref: np.ndarray, query: np.ndarray, metric: str, gt: GroundTruth, settings: CellSettings = _DEFAULT, *,
               skip: dict[str, str] | None = None, predictions: dict[str, MatchResult] | None = None,
               timer: Timer = no_timer, learned: dict[str, tuple[np.ndarray, np.ndarray]] | None = None
               ) -> tuple[dict[str, dict[str, Any]], dict[str, PRCurve], list[str]]:
    """The cell ``ref → query`` from its ``(N, D)`` descriptors: :func:`evaluate_cell` on the dense
    ``D`` up to :data:`TILED_CELLS` entries, :func:`evaluate_cell_from_descriptors` in tiles beyond
    (``learned``: the learned matchers' sequence descriptors, dense path only).

    Returns:
        The metric rows and curves, and the run-log lines (how a tiled cell spent its memory).

    Raises:
        NonFiniteDistances: NaN/inf distances, checked on both paths before any matcher runs.
    """
    t0 = time.perf_counter()
    if len(ref) * len(query) > TILED_CELLS:  # full routes: tiles from the descriptors, bounded memory
        with timer("distances"):
            bad = non_finite_distances(ref, query, metric)
        if bad:
            raise NonFiniteDistances(bad)
        info: dict[str, Any] = {}
        rows, curves = evaluate_cell_from_descriptors(ref, query, metric, gt, settings, skip=skip,
                                                      predictions=predictions, info=info, timer=timer)
        return rows, curves, [tiled_note(info, len(ref), len(query), metric, time.perf_counter() - t0)] if info else []
    with timer("distances"):
        D = pairwise_distances(ref, query, metric)
        finite = np.isfinite(D).all()
    if not finite:
        raise NonFiniteDistances(int((~np.isfinite(D)).sum()))
    rows, curves = evaluate_cell(D, gt, settings, skip=skip, predictions=predictions, timer=timer,
                                 descriptors=(ref, query, metric), learned=learned)
    return rows, curves, []


#: Query rows of one block of :func:`non_finite_distances` (bounded memory on full routes).
CHECK_ROWS = 2048


def non_finite_distances(r: np.ndarray, q: np.ndarray, metric: str) -> int:
    """NaN/inf values of the ``metric`` distances ``r × q`` (the tiled path never holds the whole
    matrix): 0 at once for finite descriptors too small for any sum to overflow float32, else
    counted a block of :data:`CHECK_ROWS` queries at a time."""
    if np.isfinite(r).all() and np.isfinite(q).all():
        # the largest magnitude without an |x| copy of either (0.45 GB at 27,592 × 4096 float32)
        big = float(max(r.max(initial=0.0), -r.min(initial=0.0), q.max(initial=0.0), -q.min(initial=0.0)))
        if metric == "cosine" or (2.0 * big) ** 2 * max(r.shape[1], 1) < float(np.finfo(np.float32).max) / 4:
            return 0
    return sum(int((~np.isfinite(pairwise_distances(r, q[i:i + CHECK_ROWS], metric))).sum())
               for i in range(0, len(q), CHECK_ROWS))


def tiled_note(info: dict[str, Any], n_ref: int, n_query: int, metric: str, seconds: float) -> str:
    """One run-log line: how the tiled SeqSLAM of a cell spent its memory budget, and its time."""
    recomputed = info.get("recomputed_chunks", 0)
    return (f"tiled SeqSLAM over {n_ref}×{n_query} ({metric}): {info['kept_chunks']} of {info['n_chunks']} chunks of "
            f"{info['chunk']} queries kept in a {info['memory_mb'] / 1024:.1f} GiB budget ({info['memory_from']}), "
            + (f"{recomputed} recomputed" if recomputed else "none recomputed")
            + f"; cell {seconds:.1f} s")


def evaluate_cell_from_descriptors(ref: np.ndarray, query: np.ndarray, metric: str, gt: GroundTruth,
                                   settings: CellSettings = _DEFAULT, *, skip: dict[str, str] | None = None,
                                   predictions: dict[str, MatchResult] | None = None, info: dict | None = None,
                                   timer: Timer = no_timer) -> tuple[dict[str, dict[str, Any]], dict[str, PRCurve]]:
    """:func:`evaluate_cell` for cells too large for a dense ``D``: the same numbers, computed in
    tiles from the ``(N, D)`` descriptors within ``settings.memory_mb`` of extra memory (None: from
    the machine, :func:`~vprbench.scoring.tiled_plan.machine_memory_mb`), SeqSLAM on
    ``settings.device``. ``info``: filled as :func:`~vprbench.scoring.seqslam_tiled.seqslam_from_descriptors`
    fills it. A plugin matcher needs a dense ``D``: its row is ``n/a`` with the reason. Under
    ``soft_ground_truth="mask"`` the queries whose SeqSLAM match is soft-only are searched again
    on the CPU from their windows' distance blocks (after one more pass for the enhancement's
    shift), so on a GPU their confidences may differ from the dense path's by float rounding."""
    from vprbench.scoring.knn import (BlockNeighbours, neighbours_needed, single_image_from_descriptors,
                                      single_image_from_neighbours)
    from vprbench.scoring.seqslam_tiled import seqslam_from_descriptors

    ns = recall_ns(settings.recall_at)
    gt = scored_ground_truth(gt, settings.soft_ground_truth)
    masking = settings.soft_ground_truth == "mask" and has_soft(gt)
    shape = (len(ref), len(query))
    specs = matcher_specs(settings.matchers)
    skip = {**{s.name: (f"matcher {s.name!r} needs a dense difference matrix, and this cell has {shape[0]}×{shape[1]} "
                        f"entries (more than {TILED_CELLS:,}); score it on fewer frames or leave the plugin out")
               for s in specs if s.name not in ("seqslam", "single") and s.transform is None}, **(skip or {})}
    # SeqSLAM's first pass computes D in the ranking's own blocks: the single-image neighbours are
    # taken from them as they pass (BlockNeighbours), so no distance is computed twice for it.
    exclude = gt.soft if masking else None
    neighbours = BlockNeighbours(len(ref), len(query), neighbours_needed(settings.single_confidence,
                                                                         settings.matcher.r_window, ns[-1], exclude))
    with timer("seqslam"):
        window = settings.config_of("seqslam").window
        seq = (_skipped(shape) if "seqslam" in skip else
               in_window(seqslam_from_descriptors(ref, query, metric, settings.matcher, device=settings.device,
                                                  memory_mb=settings.memory_mb, info=info, tap=neighbours.add,
                                                  workers=settings.workers), window, settings.matcher.ds, len(ref)))
        if masking and "seqslam" not in skip:
            columns = streamed_enhanced(lambda a, b: pairwise_distances(ref, query[a:b], metric), len(ref),
                                        len(query), settings.matcher)
            seq = remask_seqslam(seq, gt, settings.matcher, columns, len(ref), window)
    with timer("single"):
        single, ranked = single_image_from_neighbours(*neighbours.result(ref, query, metric), settings.single_confidence,
                                                      settings.matcher.r_window, ranks=ns[-1], exclude=exclude)
        if masking:
            single = unscore_masked(single, gt)
    if info is not None:
        info["ranking_blocks_shared"] = neighbours.shared
    results = {"seqslam": seq, "single": single}
    for spec in specs:  # sequence descriptors: nearest neighbours in blocks, like single-image matching
        if spec.transform is not None and spec.name not in skip:
            with timer(_stage_of(spec)):
                config = settings.config_of(spec.name)
                res, _ = single_image_from_descriptors(spec.transform(ref, config), spec.transform(query, config),
                                                       spec.distance, settings.single_confidence,
                                                       settings.matcher.r_window, ranks=1, backend="dense",
                                                       exclude=gt.soft if masking else None)
                results[spec.name] = unscore_masked(res, gt) if masking else res
    results.update({s.name: _skipped(shape) for s in specs if s.name not in results})
    with timer("metrics"):
        return _score(results, ranked, gt, settings, ns, skip, predictions)


def _needs_descriptors(specs, descriptors) -> dict[str, str]:
    """Sequence-descriptor matchers that cannot run on ``D`` alone → why."""
    if descriptors is not None:
        return {}
    return {s.name: f"matcher {s.name!r} compares sequence descriptors, and this cell was given a difference "
                    "matrix only; score it from the descriptors (vprbench run, or vprbench.score)"
            for s in specs if s.transform is not None}


def _needs_training(specs, learned) -> dict[str, str]:
    """Matchers learned on training descriptors whose sequence descriptors this cell lacks → why."""
    return {s.name: f"matcher {s.name!r} is learned on the training split's descriptors, and this cell was given "
                    "none (vprbench.score and --executor ray do not make them); score it with vprbench run on the "
                    "local executor"
            for s in specs if s.fit is not None and s.name not in (learned or {})}


def _sequence_distances(spec: MatcherSpec, descriptors: tuple[np.ndarray, np.ndarray, str],
                        settings: CellSettings) -> np.ndarray:
    """``D'[ref, query]`` of the cell's descriptors after ``spec.transform``, under ``spec.distance``."""
    from vprbench.scoring.distances import pairwise_distances

    ref, query, _metric = descriptors
    config = settings.config_of(spec.name)
    return pairwise_distances(spec.transform(ref, config), spec.transform(query, config), spec.distance)


def _stage_of(spec: MatcherSpec) -> str:
    """The timing stage of a matcher: its own for the built-ins, ``metrics`` for a plugin's."""
    return spec.name if spec.builtin else "metrics"


def _checked(spec: MatcherSpec, res: Any, shape: tuple[int, int]) -> MatchResult:
    """A matcher's output, refused in one line unless it is a (Q,) best reference and confidence."""
    n_ref, n_q = shape
    ok = isinstance(res, MatchResult)
    if ok:
        best, conf = np.asarray(res.best_ref), np.asarray(res.confidence)
        ok = (best.shape == (n_q,) and conf.shape == (n_q,) and np.issubdtype(best.dtype, np.integer)
              and np.issubdtype(conf.dtype, np.number) and bool(((best >= -1) & (best < n_ref)).all()))
    if not ok:
        raise ConfigError(f"matcher {spec.name!r} ({getattr(spec.fn, '__module__', '?')}) returned {type(res).__name__} "
                          f"that is not MatchResult(best_ref, confidence) with best_ref ({n_q},) integers in -1..{n_ref - 1} "
                          f"and confidence ({n_q},) numbers; fix the matcher")
    if spec.builtin:
        return res
    return MatchResult(best.astype(np.int64), conf.astype(np.float64))


def _skipped(shape: tuple[int, int]) -> MatchResult:
    """A matcher that was not run: no query scored."""
    n_q = shape[1]
    return MatchResult(np.full(n_q, -1, dtype=np.int64), np.full(n_q, np.nan))


def _score(results: dict[str, MatchResult], ranked: np.ndarray, gt: GroundTruth, settings: CellSettings,
           ns: tuple[int, ...], skip: dict[str, str], predictions: dict[str, MatchResult] | None
           ) -> tuple[dict[str, dict[str, Any]], dict[str, PRCurve]]:
    metrics = metric_specs()
    columns = {m.column for m in metrics}
    # recall@N beyond the fixed columns: single-image ranking only (SeqSLAM returns one match per query).
    extra = [n for n in ns if recall_column(n) not in columns]
    n_pos = int(gt.has_match.sum())
    rows: dict[str, dict[str, Any]] = {}
    curves: dict[str, PRCurve] = {}
    for spec in matcher_specs(settings.matchers):
        name = spec.name
        res = results[name]
        curve = pr_curve(res.best_ref, res.confidence, gt)
        curves[name] = curve
        n_scored = int((res.scored & ~np.isnan(res.confidence)).sum())
        cell = Cell(name, res, gt, curve, ranked, settings)
        row: dict[str, Any] = {m.column: (_value(m, cell) if m.matchers is None or name in m.matchers else float("nan"))
                               for m in metrics}
        row.update({recall_column(n): (recall_at_k(ranked[:, :n], gt, settings.recall_over) if name == "single"
                                       else float("nan")) for n in extra})
        row.update({"n_queries": gt.n_query, "n_queries_with_match": n_pos, "n_unscored": gt.n_query - n_scored,
                    "recall_over": settings.recall_over, "status": "ok", "reason": ""})
        reason = ""
        if predictions is not None and name not in skip:
            predictions[name] = res
        if name in skip:
            reason = skip[name]
        elif n_pos == 0:
            reason = (f"none of the {gt.n_query} queries has a true match, so recall is undefined; check the "
                      "ground truth (tolerance, radius, positions.csv, ground_truth_new.npy)")
        elif n_scored == 0:
            reason = (f"{name} scored none of the {gt.n_query} queries"
                      + (f" (SeqSLAM needs more than ds={settings.matcher.ds} query frames); lower --set matcher.ds=… "
                         "or use more test frames" if name == "seqslam" else ""))
        if reason:
            row.update({m.column: float("nan") for m in metrics}, status="n/a", reason=reason)
            row.update({recall_column(n): float("nan") for n in extra})
        rows[name] = row
    return rows, curves


def _value(spec, cell: Cell) -> float:
    """A metric's value for one matcher's row; a plugin's is refused in one line unless a real number."""
    value = spec.fn(cell)
    if spec.builtin:
        return value
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = None
    if number is None or isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"metric {spec.column!r} ({getattr(spec.fn, '__module__', '?')}) returned {value!r} for "
                          f"matcher {cell.matcher!r}, not a number; fix the metric (return a float, NaN where undefined)")
    return number

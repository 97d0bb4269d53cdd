"""The built-in matchers and metrics, and the recall@N columns.

Each matcher and metric declares itself where it is defined (:mod:`vprbench.scoring.registry`:
``@register_matcher`` in :mod:`vprbench.scoring.matching`, ``@register_metric`` in
:mod:`vprbench.scoring.metrics`). :data:`METRICS` and :data:`MATCHERS` are the built-in ones: what a
run folder written before ``run.json`` recorded its own (``scoring``) was scored with. A run's own
columns and rows come from the registries at run time (:func:`~vprbench.scoring.registry.metric_specs`).
"""
from __future__ import annotations

import re

from vprbench.scoring.registry import MatcherSpec, MetricSpec, matcher_specs, metric_specs  # noqa: F401 (re-exported)

#: The built-in metrics, in table order.
METRICS = tuple(s for s in metric_specs() if s.builtin)
#: The built-in matchers, in table order.
MATCHERS = tuple(s for s in matcher_specs() if s.builtin)
METRIC_LABELS = {m.column: m.label for m in METRICS}
MATCHER_TITLES = {m.name: m.title for m in MATCHERS}

#: Recall@N values every run reports (``r_at_1``, ``r_at_5``); ``--set metrics.recall_at=…`` adds more.
DEFAULT_RECALL_AT = (1, 5)
_RECALL = re.compile(r"^r_at_([1-9][0-9]*)$")


def recall_column(n: int) -> str:
    """``r_at_<n>``: the ``metrics.csv`` column of recall@n."""
    return f"r_at_{int(n)}"


def recall_n(column: str) -> int | None:
    """``n`` of a recall@n column (``r_at_10`` → 10), ``None`` for any other column (``r_at_100p``)."""
    m = _RECALL.match(column)
    return int(m.group(1)) if m else None


def recall_ns(recall_at=DEFAULT_RECALL_AT) -> tuple[int, ...]:
    """The recall@N values a run reports: the default ones plus ``recall_at``, ascending."""
    return tuple(sorted({*DEFAULT_RECALL_AT, *(int(n) for n in recall_at)}))


def metric_label(column: str) -> str:
    """Table label of a metric column: ``AUC``, ``R@1``, ``R@10`` …"""
    n = recall_n(column)
    return METRIC_LABELS.get(column) or (f"R@{n}" if n is not None else column)

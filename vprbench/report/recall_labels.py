"""recall@N's denominator in the report: labels for table headings and figures, and the merge rule.

A run records per ``metrics.csv`` row which denominator its recall@N values have (``recall_over``:
``matchable``, the queries with a true match; ``all``, every query — absent in runs that kept the
default, read as ``matchable``). Every table and figure with R@N says which one it shows, and runs
whose rows of one dataset divide by different denominators are never averaged (docs/architecture.md
invariant 3): the merge refuses them (:func:`vprbench.store.run_tables.recall_over_differences`).
"""
from __future__ import annotations

from typing import Iterable


from vprbench.store.run_tables import DEFAULT, filled, values_of  # noqa: F401 (re-exported)
from vprbench.store.run_format import recall_n

#: What each denominator means, in the words of the tables' notes.
MEANING = {
    "matchable": "divided by the queries that have a true match (VPR_Tutorial's recallAtK; the route datasets' "
                 "default here)",
    "all": "divided by all queries, a query without a true match counting as a miss (VPR-methods-evaluation, "
           "VPR-Bench; the default for those layouts)",
}


def heading(label: str, column: str, over: str) -> str:
    """A table heading: ``R@1 [all]`` for a recall@N column, ``label`` unchanged for any other
    (AUC, R@100P and EP come from the PR curve, which always divides by the matchable queries)."""
    return f"{label} [{over}]" if recall_n(column) is not None else label


def axis_label(overs: Iterable[str]) -> str:
    """The y-axis label of a recall@N figure."""
    overs = list(dict.fromkeys(overs))
    if len(overs) == 1:
        return {"all": "recall@N (of all queries)", "matchable": "recall@N (of queries with a match)"}[overs[0]]
    return "recall@N (denominator per method: see the tables)"


def note(overs: Iterable[str]) -> str:
    """The table note that explains the ``[…]`` after R@N."""
    return "R@N [d]: " + "; ".join(f"[{o}] {MEANING[o]}" for o in dict.fromkeys(overs) if o in MEANING) + \
        " (choose with --set metrics.recall_over=matchable|all)."

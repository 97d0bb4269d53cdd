"""Paired differences: each method against a reference method (or a variant against its base) on the
same bootstrap draws of queries and seeds, with the interval and a "within noise" verdict.
"""
from __future__ import annotations

import pandas as pd

from vprbench.report.intervals import LEVEL, bootstrap_for
from vprbench.report.tables.common import Table, methods_in
from vprbench.store.run_format import safe_name
from vprbench.store.run_reader import RunSet


def paired_table(rs: RunSet, matcher: str, against: str, methods: list[str], title: str, name: str) -> Table | None:
    """Paired differences of mean AUC, ``method − against``, per dataset, with their bootstrap
    interval; "within noise" where the interval contains 0 (see :mod:`.intervals`)."""
    boot = bootstrap_for(rs, matcher)
    datasets = [d for d in rs.dataset_order if ((rs.metrics["dataset"] == d) & (rs.metrics["method"] == against)).any()]
    display = pd.DataFrame("", index=methods, columns=datasets, dtype=object)
    records = []
    for m in methods:
        for d in datasets:
            diff = boot.paired_difference(d, m, against)
            if diff is None:
                display.at[m, d] = "no per-query data" if ((rs.metrics["dataset"] == d) & (rs.metrics["method"] == m)).any() \
                    else "not run"
                continue
            verdict = "within noise" if diff.contains_zero else ("better" if diff.low > 0 else "worse")
            display.at[m, d] = f"{diff.estimate:+.3f} [{diff.low:+.3f}, {diff.high:+.3f}] {verdict}"
            records.append({"dataset": d, "method": m, "against": against, "matcher": matcher,
                            "difference": diff.estimate, "ci_low": diff.low, "ci_high": diff.high,
                            "replicates": diff.replicates, "verdict": verdict})
    if not records:
        return None
    best = pd.DataFrame(False, index=display.index, columns=display.columns)
    display.index = best.index = [rs.labels.get(m, m) for m in methods]
    data = pd.DataFrame(records)
    data["method_label"] = data["method"].map(rs.labels)
    notes = [f"Mean AUC (over pairs, then seeds/runs) of each row minus {rs.labels.get(against, against)}; "
             f"[a, b] is the {LEVEL:.0%} paired bootstrap interval (the same query draws for both methods, seeds/runs "
             "resampled); 'within noise' where it contains 0."]
    return Table(name, title, display, best, data, notes)


def paired_tables(rs: RunSet, matcher: str, against: tuple[str, ...] = ("seqslam-sad",)) -> list[Table]:
    """Variants (``base[…]``) against their base method — the ablation table — and every method
    against each method of ``against`` that is in the runs (default ``seqslam-sad``, the paper's
    baseline; ``vprbench report --against seqslam-sad,mdfl`` adds every method minus MDFL)."""
    out = []
    methods = methods_in(rs, rs.dataset_order)
    bases = dict.fromkeys(m.partition("[")[0] for m in methods if "[" in m)
    for base in bases:
        variants = [m for m in methods if m.startswith(base + "[")]
        if base in methods and variants:
            t = paired_table(rs, matcher, base, variants, f"Ablation — {rs.labels.get(base, base)} variants minus "
                             f"the full model, {rs.matcher_title(matcher)}",
                             f"ablation_{safe_name(base)}_{matcher}")
            out += [t] if t else []
    for reference in dict.fromkeys(against):
        if reference not in methods or len(methods) < 2:
            continue
        others = [m for m in methods if m != reference]
        label = rs.labels.get(reference, reference)
        t = paired_table(rs, matcher, reference, others, f"Paired differences against {label}, "
                         f"{rs.matcher_title(matcher)}", f"paired_vs_{safe_name(reference)}_{matcher}")
        out += [t] if t else []
    return out

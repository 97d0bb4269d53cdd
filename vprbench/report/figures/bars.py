"""Bars and points: AUC per condition pair (paper Fig. 8) and ms per image against bytes per descriptor.
"""
from __future__ import annotations


import math
from pathlib import Path

import numpy as np
from matplotlib.ticker import FuncFormatter

from vprbench.store.run_format import safe_name
from vprbench.store.run_reader import RunSet
from vprbench.report.figures.common import Figure, label_width, panels, save_figure


def auc_bars_figure(rs: RunSet, dataset: str, matcher: str, out: Path, colors: dict[str, str],
                    formats: tuple[str, ...]) -> Figure | None:
    """AUC per condition pair of one dataset, grouped bars per method (± std over runs)."""
    rows = rs.metrics[(rs.metrics["dataset"] == dataset) & (rs.metrics["matcher"] == matcher)]
    if rows.empty:
        return None
    agg = rows.groupby(["pair", "method"], sort=False)["auc"].agg(["mean", "std", "count"])
    pairs = list(dict.fromkeys(rows["pair"]))
    methods = [m for m in rs.method_order if m in set(rows["method"])]
    width = min(0.8 / len(methods), 0.3)  # a lone method's bar stays bar-shaped
    labels = [rs.labels.get(m, m) for m in methods]
    # ≥ 0.8 in per pair keeps the pair labels apart
    title = f"AUC per condition pair — {dataset}, {rs.matcher_title(matcher)}"
    fig, (ax,) = panels(1, 1, panel=(max(4.6, len(pairs) * max(0.8, 0.3 + 0.14 * len(methods))),
                                      2.6), right=label_width(labels), top=0.35, bottom=0.6,
                         title=title)
    x = np.arange(len(pairs))
    for i, m in enumerate(methods):
        stats = agg.xs(m, level="method").reindex(pairs)
        err = stats["std"].fillna(0.0).to_numpy() if stats["count"].max() > 1 else None
        ax.bar(x + (i - (len(methods) - 1) / 2) * width, stats["mean"].to_numpy(), width,
               yerr=err, capsize=2, color=colors[m], label=rs.labels.get(m, m))
    ax.set_xticks(x, pairs)
    ax.set_xlabel("condition pair (reference-query)")
    ax.set_ylabel("AUC")
    ax.set_ylim(0, 1.0)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1),
              fontsize=8, frameon=False)
    ax.set_title(title, fontsize=10)
    name = f"auc_pairs_{safe_name(dataset)}_{matcher}"
    n_runs = int(agg["count"].max())
    caption = ("Bars: AUC of each method per condition pair"
               + (f"; mean over up to {n_runs} runs, error bars = std" if n_runs > 1 else "")
               + ".")
    return Figure(name, title, caption, save_figure(fig, out, name, formats))


def speed_size_figure(rs: RunSet, out: Path, colors: dict[str, str],
                      formats: tuple[str, ...]) -> Figure | None:
    """ms per image (x) against bytes per descriptor (y), one point per method.

    A method's point is its mean over datasets and runs; axes are logarithmic where the values
    spread over more than a factor of 10.
    """
    ok = rs.methods[(rs.methods["status"] == "ok") & rs.methods["ms_per_image"].notna()
                    & rs.methods["bytes_per_descriptor"].notna()]
    if ok.empty:
        return None
    pts = ok.groupby("method", sort=False)[["ms_per_image", "bytes_per_descriptor"]].mean()
    pts = pts.reindex([m for m in rs.method_order if m in pts.index])
    labels = [rs.labels.get(m, m) for m in pts.index]
    fig, (ax,) = panels(1, 1, panel=(4.2, 3.2), left=1.0, right=label_width(labels),
                         top=0.35, bottom=0.55)
    for m, r in pts.iterrows():
        ax.scatter(r["ms_per_image"], r["bytes_per_descriptor"], s=50, color=colors[m],
                   edgecolor="black", linewidth=0.5, zorder=3, label=rs.labels.get(m, m))
    # A legend, not text next to the points: methods of similar cost would overlap.
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=8, frameon=False)
    for axis, values in (("x", pts["ms_per_image"]), ("y", pts["bytes_per_descriptor"])):
        positive = values[values > 0]
        if len(positive) == len(values) and positive.max() / positive.min() > 10:
            getattr(ax, f"set_{axis}scale")("log")
            # plain numbers (0.1, 1, 10) read better than powers of ten
            getattr(ax, f"{axis}axis").set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            # whole decades: at least two labelled ticks, whatever the values
            lo = 10 ** math.floor(math.log10(positive.min() / 1.5))
            hi = 10 ** math.ceil(math.log10(positive.max() * 1.5))
        else:
            lo, hi = 0, values.max() * 1.25 or 1
        getattr(ax, f"set_{axis}lim")(lo, hi)
    ax.set_xlabel("inference time (ms per image)")
    ax.set_ylabel("descriptor size (bytes)")
    ax.grid(alpha=0.3)
    title = "Inference time and descriptor size"
    ax.set_title(title, fontsize=10)
    device = ", ".join(sorted({str((r.record.get("config") or {}).get("device", "?"))
                               for r in rs.runs}))
    caption = (f"One point per method: mean over datasets and runs of describe() time per image "
               f"(device: {device}) and stored bytes per descriptor. Lower-left is cheaper.")
    return Figure("speed_size", title, caption, save_figure(fig, out, "speed_size", formats))


def probe_auc_figure(rs: RunSet, matcher: str, out: Path, colors: dict[str, str],
                     formats: tuple[str, ...]) -> Figure | None:
    """Condition probe accuracy (x) against mean AUC over condition pairs (y, ``matcher``), one
    point per method × seed × dataset (× run), chance marked: does invariance predict recognition?"""
    from vprbench.report.condition import condition_probes, seed_key

    probes = condition_probes(rs).dropna(subset=["probe"])
    rows = rs.metrics[rs.metrics["matcher"] == matcher]
    if probes.empty or rows.empty:
        return None
    rows = rows.assign(seed_key=[seed_key(s) for s in rows["seed"]])
    auc = rows.groupby(["run_id", "dataset", "method", "seed_key"], sort=False)["auc"].mean()
    pts = probes.assign(auc=[auc.get((p.run_id, p.dataset, p.method, p.seed), np.nan) for p in probes.itertuples()])
    pts = pts.dropna(subset=["auc"])
    if pts.empty:
        return None
    methods = [m for m in rs.method_order if m in set(pts["method"])]
    datasets = [d for d in rs.dataset_order if d in set(pts["dataset"])]
    markers = dict(zip(datasets, "osD^vP*X<>"))
    labels = [rs.labels.get(m, m) for m in methods] + (datasets if len(datasets) > 1 else [])
    fig, (ax,) = panels(1, 1, panel=(4.2, 3.2), left=0.9, right=label_width(labels), top=0.35, bottom=0.55)
    shown: set[str] = set()
    for m in methods:
        for d in datasets:
            sel = pts[(pts["method"] == m) & (pts["dataset"] == d)]
            if len(sel):
                ax.scatter(sel["probe"], sel["auc"], s=45, color=colors[m], marker=markers.get(d, "o"),
                           edgecolor="black", linewidth=0.5, zorder=3,
                           label=None if m in shown else rs.labels.get(m, m))
                shown.add(m)
    for chance in sorted(set(pts["chance"].round(3))):
        ax.axvline(chance, color="grey", linestyle="--", linewidth=1, zorder=1)
    ax.text(min(pts["chance"]), 1.0, " chance", color="grey", fontsize=7, va="top")
    if len(datasets) > 1:
        for d in datasets:
            ax.scatter([], [], marker=markers.get(d, "o"), color="white", edgecolor="black", label=d)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=8, frameon=False)
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("condition probe accuracy (training frames)")
    ax.set_ylabel(f"mean AUC over pairs ({matcher})")
    ax.grid(alpha=0.3)
    title = "Condition leakage against recognition"
    ax.set_title(title, fontsize=10)
    caption = (f"One point per method × seed × dataset: x, the accuracy of a fresh linear probe reading the condition "
               f"from the method's descriptors of training frames (places it never saw; dashed: chance); y, the mean "
               f"{rs.matcher_title(matcher)} AUC over condition pairs of the test split."
               + (f" Markers: datasets ({', '.join(f'{markers[d]} {d}' for d in datasets)})." if len(datasets) > 1 else ""))
    return Figure("condition_probe_vs_auc", title, caption, save_figure(fig, out, "condition_probe_vs_auc", formats))

"""Does condition leakage predict cross-condition recognition? Spearman rank correlation of the
condition probe (``run.json`` ``methods.<key>.diagnostics.condition_probe``) against the mean AUC
over condition pairs (``metrics.csv``, one matcher), one point per method × seed × dataset of the
given run folders, with a percentile bootstrap interval over those points.

    python experiments/condition-invariance/leakage_vs_auc.py RUN_DIR [RUN_DIR ...] [--matcher seqslam]
        [--own-only] [--boot 2000]

``--own-only`` leaves out the ``remove_condition=inlp`` variants (only each method's own
descriptors). A unit (dataset, method, seed) that several of the given folders score — raw pixels
in every run of a dataset, a seed run again — is one point, the first folder's (:func:`unique`),
so a repeated method does not weigh twice. Prints the points, then ρ and its 95 % interval,
overall and per dataset.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import spearmanr


def points(run_dir: Path, matcher: str) -> pd.DataFrame:
    """``(dataset, method, seed, probe, chance, auc)`` per scored unit of one run folder."""
    methods = json.loads((run_dir / "run.json").read_text(encoding="utf-8"))["methods"]
    metrics = pd.read_csv(run_dir / "metrics.csv")
    metrics = metrics[(metrics.matcher == matcher) & (metrics.status == "ok")]
    metrics = metrics.assign(seed=metrics.seed.fillna(-1).astype(int))
    auc = metrics.groupby(["dataset", "method", "seed"]).auc.mean()
    rows = []
    for key, entry in methods.items():
        diag = entry.get("diagnostics") or {}
        if diag.get("condition_probe") is None:
            continue
        dataset, rest = key.split("/", 1)
        method, _, seed = rest.partition("@seed")
        seed = int(seed) if seed else -1
        if (dataset, method, seed) in auc.index:
            rows.append({"dataset": dataset, "method": method, "seed": seed, "probe": diag["condition_probe"],
                         "chance": diag["condition_probe_chance"], "auc": float(auc[(dataset, method, seed)])})
    return pd.DataFrame(rows)


def unique(df: pd.DataFrame) -> tuple[pd.DataFrame, int]:
    """``(df without repeated units, how many rows were dropped)``: the first row of each
    ``(dataset, method, seed)`` is kept (``df`` in the order of the run folders given)."""
    kept = df.drop_duplicates(["dataset", "method", "seed"], keep="first")
    return kept, len(df) - len(kept)


def spearman_interval(df: pd.DataFrame, boot: int, seed: int = 0) -> tuple[float, float, float]:
    """``(rho, low, high)``: Spearman's ρ of probe vs AUC and a 95 % percentile bootstrap over points."""
    rho = float(spearmanr(df.probe, df.auc).statistic)
    rng = np.random.default_rng(seed)
    x, y = df.probe.to_numpy(), df.auc.to_numpy()
    draws = []
    for _ in range(boot):
        i = rng.integers(0, len(df), len(df))
        if len(np.unique(x[i])) > 1 and len(np.unique(y[i])) > 1:
            draws.append(spearmanr(x[i], y[i]).statistic)
    low, high = np.percentile(draws, [2.5, 97.5]) if draws else (float("nan"), float("nan"))
    return rho, float(low), float(high)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--matcher", default="seqslam")
    ap.add_argument("--own-only", action="store_true")
    ap.add_argument("--boot", type=int, default=2000)
    args = ap.parse_args()
    df = pd.concat([points(r, args.matcher) for r in args.runs], ignore_index=True)
    if args.own_only:
        df = df[~df.method.str.contains("remove_condition=inlp", regex=False)]
    df, repeated = unique(df)
    if repeated:
        print(f"{repeated} repeated (dataset, method, seed) points left out: the first run folder's kept")
    print(df.sort_values(["dataset", "method", "seed"]).to_string(index=False))
    groups = [("all", df)] + list(df.groupby("dataset"))
    for name, part in groups:
        if len(part) < 3:
            print(f"{name}: {len(part)} points, too few for a rank correlation")
            continue
        rho, low, high = spearman_interval(part, args.boot)
        print(f"{name}: Spearman rho(probe, mean {args.matcher} AUC) = {rho:+.3f} [{low:+.3f}, {high:+.3f}], "
              f"{len(part)} points")


if __name__ == "__main__":
    main()

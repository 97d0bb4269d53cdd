"""Does data size explain it? SeqSLAM AUC against the number of training places (issue 19 item 5).

Every point is one ``vprbench run`` on ``synthetic-seasons`` with the route and test split of the
largest size (``--set dataset.train_frames=MAX``) and training on its first N places per traversal
(``--set dataset.train_used=N``), so every size is scored on the very same test frames. The learned
methods train for a matched number of optimiser steps at every size: MDFL's ``quick`` schedule
(12 epochs of up to 1024 frames, batch 64) and ``cnn-gem`` at 12 epochs of 16 batches of 64 frames
(192 steps each); where a size has fewer than 1024 training frames (or 16 batches of places), the
epochs are raised so that every method still takes ~192 steps. Raw pixels (``seqslam-sad``) learn nothing: a horizontal line.

    python experiments/size-curve/size_curve.py --out results/size-curve --sizes 150,600,2400 --seeds 0,1,2
    python experiments/size-curve/size_curve.py --out results/size-curve --figure results/size-curve/size_curve.png  # plot only

Runs resume (each size is one run folder named ``size-<N>``); ``--figure`` draws what is there.
Run it with one torch thread on a shared machine (``--threads 1`` is passed to every run).
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import pandas as pd

STEPS = 192  # optimiser steps of every learned method at every size: MDFL quick's 12 × 1024 / 64
BATCH = 64


def methods_for(n_places: int, n_conditions: int, extra: list[str]) -> list[str]:
    """The runs' ``--methods`` at one size: MDFL's epochs raised so a small set still takes ~STEPS steps."""
    frames = int(n_places * (1 - 0.15)) * n_conditions  # the validation slice (15 % of places) is held out
    per_epoch = max(1, min(1024, frames) // BATCH)
    epochs = max(12, math.ceil(STEPS / per_epoch))
    mdfl = f"epochs={epochs}" if epochs != 12 else ""
    variants = [f"mdfl[{mdfl}]" if mdfl else "mdfl"]
    for v in extra:  # e.g. "w_place=1": the best weights chosen on validation
        variants.append(f"mdfl[{','.join(x for x in (mdfl, v) if x)}]")
    gem_batches = max(1, min(16, int(n_places * (1 - 0.15)) // 16))  # P×K batches of 16 places, at most 16
    return ["seqslam-sad", *variants, f"cnn-gem[epochs={max(12, math.ceil(STEPS / gem_batches))},max_batches=16]"]


def run_sizes(out: Path, sizes: list[int], seeds: str, extra: list[str], threads: int) -> None:
    from vprbench.engine.config import build_config
    from vprbench.engine.runner import run

    for n in sizes:
        methods = methods_for(n, 4, extra)
        cfg = build_config(None, [f"dataset.train_frames={max(sizes)}", f"dataset.train_used={n}"],
                           methods=methods, datasets=["synthetic-seasons"], seeds=seeds, threads=threads)
        print(f"size {n}: {', '.join(methods)}", flush=True)
        run(cfg, out, run_id=f"size-{n}", command=f"size_curve.py size {n}")


def collect(out: Path) -> pd.DataFrame:
    """Mean SeqSLAM AUC over condition pairs per (size, method, seed), from each run's metrics.csv."""
    rows = []
    for folder in sorted(out.glob("size-*")):
        n = int(folder.name.split("-", 1)[1])
        m = pd.read_csv(folder / "metrics.csv", dtype={"seed": str})
        m = m[(m.matcher == "seqslam") & (m.status == "ok")]
        for (method, seed), g in m.groupby(["method", m.seed.fillna("")]):
            family = method.split("[")[0] + ("+place" if "w_place" in method else "") + ("+adv" if "w_adv" in method else "")
            rows.append({"places": n, "method": family, "seed": seed, "auc": g.auc.mean()})
    return pd.DataFrame(rows)


def figure(df: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for method, g in df.groupby("method"):
        stats = g.groupby("places").auc.agg(["mean", "std", "count"]).reset_index()
        if method == "seqslam-sad":
            ax.axhline(stats["mean"].mean(), color="k", ls="--", lw=1, label="raw pixels (seqslam-sad)")
            continue
        ax.errorbar(stats.places, stats["mean"], yerr=stats["std"].fillna(0), marker="o", capsize=3,
                    label=f"{method} ({int(stats['count'].min())} seeds, ±sd)")
    ax.set_xscale("log")
    ax.minorticks_off()  # the log axis's minor labels (2×10², …) collide with the sizes
    ax.set_xticks(sorted(df.places.unique()), [str(x) for x in sorted(df.places.unique())])
    ax.set_xlabel("training places per traversal (synthetic-seasons, 4 seasons)")
    ax.set_ylabel("mean SeqSLAM AUC, same test split")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    print(f"wrote {path}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True, help="folder of the size-<N> run folders")
    p.add_argument("--sizes", default="150,600,2400", help="training places per traversal")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--mdfl-variant", action="append", default=[], metavar="PARAMS",
                   help="an MDFL variant beside the paper's, e.g. 'w_place=1' (the weights chosen on validation)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--figure", type=Path, help="draw the figure from what --out holds (and print the table)")
    args = p.parse_args()
    if not args.figure:
        run_sizes(args.out, [int(s) for s in args.sizes.split(",")], args.seeds, args.mdfl_variant, args.threads)
    df = collect(args.out)
    table = df.groupby(["method", "places"]).auc.agg(["mean", "std", "count"]).round(3)
    print(table.to_string())
    if args.figure:
        figure(df, args.figure)
        args.figure.with_suffix(".json").write_text(json.dumps(
            {f"{m}@{n}": list(map(float, g.auc)) for (m, n), g in df.groupby(["method", "places"])}, indent=1))


if __name__ == "__main__":
    main()

"""Choose MDFL's optional weights (``w_adv``, ``w_place``, ``w_swap``) on the validation slices — never test frames.

Each candidate is trained with ``MDFL.fit`` on a dataset's *training* frames; ``fit`` itself holds
out the validation slice (the frames of the last ``validation_share`` = 15 % of the training places,
under every condition) and scores it every epoch (``val_auc``: mean SeqSLAM AUC over condition
pairs, cosine distance) and after the last (``diagnostics.validation.auc_seqslam``, with the linear
probes of the condition from ``z_G`` and ``z_C``). This script records those scores and nothing
else: it never opens a test split.

    python experiments/mdfl-weights/choose_mdfl_weights.py --out weights.jsonl             # the default grid
    python experiments/mdfl-weights/choose_mdfl_weights.py --out weights.jsonl --candidates "w_adv=0.3,w_place=1"
    python experiments/mdfl-weights/choose_mdfl_weights.py --summary weights.jsonl          # the table

Each finished fit is one JSON line in ``--out``; a rerun skips the (dataset, candidate, seed) it
finds there, so an interrupted sweep resumes. ``--summary`` prints mean ± spread per candidate and
dataset. Run it with one torch thread on a shared machine (``OMP_NUM_THREADS=1``).
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from vprbench.plugins.dataset_registry import get_dataset
from vprbench.plugins.method_registry import create_method

DATASETS = {
    "synthetic-seasons": ("synthetic-seasons", {}),
    "synthetic-weather": ("synthetic-weather", {}),
    "nordland_64x32_dev": (os.path.join(os.environ.get("VPRBENCH_REAL_DATA", "../shared/data"), "nordland_64x32_dev"),
                           dict(train_frames=788, test_frames=1000, tolerance=1)),
}
#: The default grid: the paper's MDFL, then each weight alone. Its range comes from the training-set
#: gradient diagnostics: on synthetic-seasons the encoder gradient of w_adv = 0.3 · L_Adv is ~1/20 of
#: L_Image's (grad_adv_enc ≈ 0.5 vs grad_image_enc ≈ 10) and that of w_place = 1 · L_Place ~1/5, so
#: the grid runs up to where each term's push matches L_Image's.
GRID = ["", "w_adv=0.3", "w_adv=1", "w_adv=3", "w_adv=10", "w_place=0.3", "w_place=1", "w_place=3", "w_place=10"]


def parse(candidate: str) -> dict[str, str]:
    """``"w_adv=0.3,w_place=1"`` → ``{"w_adv": "0.3", "w_place": "1"}`` (typed by the config)."""
    return dict(kv.split("=", 1) for kv in candidate.split(",") if kv)


def fit_one(dataset: str, candidate: str, seed: int, base: dict[str, str]) -> dict:
    """Train one candidate on one dataset's training frames; its validation scores and timings."""
    spec, params = DATASETS[dataset]
    ds = get_dataset(spec, **params)
    method = create_method("mdfl", {**base, **parse(candidate)}, seed=seed)
    train = ds.train_set(method.input_size, method.color)  # training frames only
    t0 = time.perf_counter()
    report = method.fit(train)
    seconds = time.perf_counter() - t0
    diag = report.diagnostics or {}
    val = diag.get("validation", {})
    return {"dataset": dataset, "candidate": candidate or "paper", "seed": seed, "base": base,
            "val_auc": val.get("auc_seqslam"), "val_pixels": val.get("pixels_auc_seqslam"),
            "val_curve": [row.get("val_auc") for row in report.log],
            "probe_z_G": diag.get("probe_condition_from_z_G"), "probe_z_C": diag.get("probe_condition_from_z_C"),
            "probe_chance": diag.get("probe_chance"),
            # the fresh probe over disjoint places (vprbench.plugins.condition), where the set has places
            "grouped_probe_z_G": diag.get("condition_probe_from_z_G"),
            "grouped_probe_z_C": diag.get("condition_probe_from_z_C"),
            "grouped_probe_chance": diag.get("condition_probe_chance"), "fit_seconds": seconds,
            "epoch_seconds": [row.get("seconds") for row in report.log], "threads": torch.get_num_threads()}


def done(path: Path) -> set[tuple[str, str, int]]:
    if not path.is_file():
        return set()
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return {(r["dataset"], r["candidate"], r["seed"]) for r in rows}


def summary(path: Path) -> None:
    """Mean (min–max) of the final validation AUC and the z_G probe per dataset and candidate."""
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    keys = sorted({(r["dataset"], r["candidate"]) for r in rows})
    print(f"{'dataset':20s} {'candidate':22s} {'seeds':>5s} {'val AUC mean (min-max)':>24s} {'probe z_G':>10s} {'s/fit':>7s}")
    for ds, cand in keys:
        mine = [r for r in rows if r["dataset"] == ds and r["candidate"] == cand]
        auc = np.array([r["val_auc"] for r in mine], dtype=float)
        probe = np.array([r["probe_z_G"] for r in mine], dtype=float)
        print(f"{ds:20s} {cand:22s} {len(mine):5d} {auc.mean():8.3f} ({auc.min():.3f}-{auc.max():.3f})"
              f"{probe.mean():10.3f} {np.mean([r['fit_seconds'] for r in mine]):7.0f}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, help="JSON-lines file the fits append to (and resume from)")
    p.add_argument("--summary", type=Path, help="print the table of a finished --out file and stop")
    p.add_argument("--datasets", default=",".join(DATASETS))
    p.add_argument("--candidates", default=";".join(GRID),
                   help="';'-separated parameter sets (empty = the paper's MDFL), e.g. 'w_adv=0.3;w_place=1'")
    p.add_argument("--seeds", default="0,1")
    p.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                   help="MDFL parameters every candidate shares (default: profile=quick, diagnostics_every=1)")
    args = p.parse_args()
    if args.summary:
        summary(args.summary)
        return
    if not args.out:
        p.error("--out is required (or --summary)")
    base = {"profile": "quick", "diagnostics_every": "1", **dict(kv.split("=", 1) for kv in args.set)}
    finished = done(args.out)
    for dataset in args.datasets.split(","):
        for candidate in args.candidates.split(";"):
            for seed in (int(s) for s in args.seeds.split(",")):
                if (dataset, candidate or "paper", seed) in finished:
                    continue
                row = fit_one(dataset, candidate, seed, base)
                with args.out.open("a") as fh:
                    fh.write(json.dumps(row) + "\n")
                print(f"{dataset} {row['candidate']} seed {seed}: val AUC {row['val_auc']:.3f}, probe z_G "
                      f"{row['probe_z_G']:.3f}, {row['fit_seconds']:.0f} s", flush=True)


if __name__ == "__main__":
    main()

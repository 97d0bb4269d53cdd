"""The validation sweep that chose ``cnn-gem``'s head, learning rate and mining (training frames only).

Every candidate is fitted with the ``standard`` profile and one changed field, seeds 0 and 1; its
per-epoch ``val_auc`` (SeqSLAM AUC on the validation slice: the last 15 % of the training places,
held out of training) is written with the fit's log and diagnostics to ``OUT/<candidate>_s<seed>.json``.
Finished candidates are skipped, so an interrupted sweep resumes. Run one sweep at a time, at low
priority, with one thread (about 45 CPU-minutes in all)::

    nice -n 10 python experiments/cnn-gem-sweep/cnn_gem_sweep.py --out cnn_gem_sweep
    nice -n 10 python experiments/cnn-gem-sweep/cnn_gem_sweep.py --out cnn_gem_sweep seasons_head   # a subset

No test frame is read: ``train_set`` holds the training split only.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import torch

from vprbench.plugins.dataset_registry import get_dataset
from vprbench.methods.place_cnn import PlaceCNNMethod

DATA = {
    "nordland": (os.path.join(os.environ.get("VPRBENCH_REAL_DATA", "../shared/data"), "nordland_64x32_dev"),
                 dict(train_frames=788, test_frames=1000, tolerance=1)),
    "seasons": ("synthetic-seasons", {}),
    "weather": ("synthetic-weather", {}),
}
NORDLAND_EPOCHS, SYNTHETIC_EPOCHS = 24, 12


def jobs() -> list[tuple[str, str, dict, int]]:
    """``(dataset, candidate, config, seed)`` in the order they ran."""
    out = []
    base = dict(profile="standard", epochs=NORDLAND_EPOCHS)
    for head in ("gem", "netvlad"):
        out += [("nordland", f"nordland_head={head}", {**base, "head": head}, s) for s in (0, 1)]
    out += [("nordland", "nordland_lr=3e-4", {**base, "lr": 3e-4}, s) for s in (0, 1)]
    out += [("nordland", "nordland_mining=off", {**base, "mining": False}, s) for s in (0, 1)]
    for ds in ("seasons", "weather"):
        for head in ("gem", "netvlad"):
            out += [(ds, f"{ds}_head={head}", dict(profile="standard", head=head, epochs=SYNTHETIC_EPOCHS), s)
                    for s in (0, 1)]
    out += [("nordland", "nordland_eps=0.2", {**base, "miner_epsilon": 0.2}, s) for s in (0, 1)]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("cnn_gem_sweep"))
    ap.add_argument("only", nargs="*", help="run only candidates whose name contains one of these")
    args = ap.parse_args()
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    loaded: dict = {}
    for ds, name, cfg, seed in jobs():
        path = args.out / f"{name}_s{seed}.json"
        if (args.only and not any(o in name for o in args.only)) or path.exists():
            continue
        if ds not in loaded:
            spec, params = DATA[ds]
            loaded = {ds: get_dataset(spec, **params).train_set((64, 64), "rgb")}
        m = PlaceCNNMethod(cfg, seed=seed)
        t0 = time.perf_counter()
        report = m.fit(loaded[ds])
        record = {"dataset": ds, "config": m.config.resolved(), "seed": seed, "fit_s": time.perf_counter() - t0,
                  "val_auc": [row["val_auc"] for row in report.log], "log": report.log,
                  "validation": report.diagnostics["validation"], "probe": report.diagnostics["probe_condition_from_z"]}
        path.write_text(json.dumps(record, indent=1))
        print(name, seed, " ".join(f"{v:.3f}" for v in record["val_auc"]), flush=True)


if __name__ == "__main__":
    main()

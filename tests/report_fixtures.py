"""Test fixture: writes a structurally valid run folder (``docs/results-format.md``).

Every number here is MADE UP by a seeded random generator, only to exercise the report's code.
These folders are test fixtures, never results; ``run.json`` says so in ``command`` and ``fixture``.
"""
from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from vprbench.store.run_format import METHOD_COLUMNS, METRIC_COLUMNS, safe_name


@dataclass(frozen=True)
class FakeMethod:
    name: str
    status: str = "ok"  # ok | skipped | failed
    reason: str | None = None
    learned: bool = False
    label: str | None = None


DEFAULT_DATASETS = {
    "synthetic-seasons": ["spring", "summer", "fall", "winter"],
    "gtav": ["sunny", "rainy", "foggy"],
}
DEFAULT_METHODS = (
    FakeMethod("mdfl", learned=True),
    FakeMethod("seqslam-sad"),
    FakeMethod("vgg16", status="skipped",
               reason="pretrained VGG16 weights not found in the torch hub cache"),
    FakeMethod("bigan", learned=True),
    FakeMethod("effnet-lite0", label="effnet-lite0 (ImageNet)"),
)
TRAINING_TERMS = ("loss_feature", "loss_gan", "loss_cond", "loss_image", "loss_total",
                  "cond_acc", "d_acc")


def _pair(ref: str, query: str) -> str:
    return f"{ref[:3]}-{query[:3]}"


def _fake_curve(rng: np.random.Generator, n: int, quality: float) -> np.ndarray:
    """A made-up PR curve, ``(n, 3)`` = threshold, precision, recall, most confident first."""
    thresholds = np.sort(rng.uniform(1.0, 3.0, n))[::-1]
    recall = np.linspace(1.0 / n, 1.0, n) * rng.uniform(0.8, 1.0)
    precision = np.clip(1.0 - (1.0 - quality) * recall ** 0.7 - rng.normal(0, 0.01, n), 0.0, 1.0)
    return np.column_stack([thresholds, precision, recall])


def _auc(curve: np.ndarray) -> float:
    """Trapezoid area from the implied start (recall 0, precision 1), as the runner defines it."""
    recall = np.concatenate([[0.0], curve[:, 2]])
    precision = np.concatenate([[1.0], curve[:, 1]])
    return float(np.sum(np.diff(recall) * (precision[1:] + precision[:-1]) / 2))


def write_fake_run(root: Path, run_id: str = "20261212-101500-a1b2c3", *,
                   datasets: dict[str, list[str]] | None = None,
                   methods: tuple[FakeMethod, ...] = DEFAULT_METHODS,
                   seed: int = 0, status: str = "complete", n_queries: int = 200,
                   curve_points: int = 120, epochs: int = 5) -> Path:
    """Write a made-up run folder ``root/run_id`` and return its path."""
    datasets = DEFAULT_DATASETS if datasets is None else datasets
    rng = np.random.default_rng(seed)
    run = Path(root) / run_id
    run.mkdir(parents=True)
    metric_rows, method_rows, record_methods, timings = [], [], {}, {}
    for dataset, conditions in datasets.items():
        for m in methods:
            label = m.label or m.name
            ok = m.status == "ok"
            method_rows.append({
                "dataset": dataset, "method": m.name, "method_label": label, "status": m.status,
                "reason": m.reason, "learned": m.learned,
                "ms_per_image": float(rng.uniform(0.05, 30.0)) if ok else None,
                "fit_seconds": float(rng.uniform(10, 300)) if ok and m.learned else 0.0 if ok else None,
                "bytes_per_descriptor": int(rng.choice([512, 2048, 8192, 16384])) if ok else None,
                "descriptor_dim": 128 if ok else None, "descriptor_dtype": "float32" if ok else None,
                "n_described": n_queries * len(conditions) if ok else None,
                "extra": json.dumps({"condition_accuracy": 0.9} if m.learned and ok else {}),
            })
            record_methods[f"{dataset}/{m.name}"] = {
                "status": m.status, "reason": m.reason, "label": label, "config": {},
                "fingerprint": hashlib.sha1(f"{m.name}/{seed}".encode()).hexdigest()[:12], "learned": m.learned}
            if not ok:
                continue
            timings[f"{dataset}/{m.name}"] = {"fit_seconds": 1.0, "describe_seconds": 1.0}
            for ref, query in itertools.combinations(conditions, 2):
                for matcher in ("seqslam", "single"):
                    quality = rng.uniform(0.2, 0.95) * (1.0 if matcher == "seqslam" else 0.5)
                    curve = _fake_curve(rng, curve_points, quality)
                    path = (run / "pr" / safe_name(dataset) / safe_name(m.name)
                            / f"{safe_name(ref)}__{safe_name(query)}__{matcher}.csv")
                    path.parent.mkdir(parents=True, exist_ok=True)
                    np.savetxt(path, curve, fmt="%.6g", delimiter=",", comments="",
                               header="threshold,precision,recall")
                    r100 = float(rng.uniform(0, 0.3))
                    metric_rows.append({
                        "dataset": dataset, "method": m.name, "method_label": label,
                        "ref_condition": ref, "query_condition": query, "pair": _pair(ref, query),
                        "matcher": matcher, "auc": _auc(curve),
                        "r_at_1": float(rng.uniform(0.1, 0.9)), "r_at_5": float(rng.uniform(0.3, 1)),
                        "r_at_100p": r100,
                        "extended_precision": (float(curve[0, 1]) + r100) / 2,
                        "n_queries": n_queries, "n_queries_with_match": n_queries - 3,
                        "n_unscored": 9 if matcher == "seqslam" else 0})
            if m.learned:
                log = {"epoch": np.arange(1, epochs + 1)}
                for term in TRAINING_TERMS:
                    start = rng.uniform(0.5, 3.0)
                    log[term] = start * np.exp(-np.arange(epochs) / 3) + rng.uniform(0, 0.1, epochs)
                log["seconds"] = rng.uniform(5, 10, epochs)
                path = run / "training" / safe_name(dataset) / f"{safe_name(m.name)}.csv"
                path.parent.mkdir(parents=True, exist_ok=True)
                pd.DataFrame(log).to_csv(path, index=False)
    pd.DataFrame(metric_rows, columns=METRIC_COLUMNS).to_csv(run / "metrics.csv", index=False)
    pd.DataFrame(method_rows, columns=METHOD_COLUMNS).to_csv(run / "methods.csv", index=False)
    record = {
        "run_id": run_id, "created": "2026-12-12T10:15:00+00:00",
        "finished": "2026-12-12T10:20:00+00:00", "status": status,
        "command": "tests/report_fixtures.py (made-up values for testing the report)",
        "fixture": True,
        "config": {"methods": [m.name for m in methods], "datasets": list(datasets), "seed": seed,
                   "device": "cpu", "matcher": {"ds": 10}, "method_config": {},
                   "dataset_config": {}, "ordered_pairs": False},
        "seed": seed,
        "datasets": {d: {"conditions": c, "frames": {}, "split": {}, "ground_truth": {},
                         "fingerprint": "0" * 12} for d, c in datasets.items()},
        "methods": record_methods,
        "versions": {"python": "3.11", "vprbench": "0.1.0"},
        "git_commit": None,
        "machine": {"platform": "fixture", "processor": "", "cpu_count": 2, "cuda": None},
        "timings": {"total_seconds": 1.0, **timings},
    }
    (run / "run.json").write_text(json.dumps(record, indent=2), encoding="utf-8")
    return run


def small_real_run(root: Path, run_id: str) -> Path:
    """A small real run into ``root/results/run_id`` with a cache of its own (``root/cache``):
    SeqSLAM-SAD on 30 synthetic test frames — tables, plots, tolerance and an example strip. Returns
    ``root/results``."""
    import os

    from vprbench.cli import main

    env = os.environ.get("VPRBENCH_CACHE")
    os.environ["VPRBENCH_CACHE"] = str(root / "cache")
    try:
        assert main(["run", "--methods", "seqslam-sad", "--out", str(root / "results"), "--run-id", run_id, "--set",
                     "dataset.train_frames=0", "--set", "dataset.gap=0", "--set", "dataset.test_frames=30"]) == 0
    finally:
        if env is None:
            os.environ.pop("VPRBENCH_CACHE")
        else:
            os.environ["VPRBENCH_CACHE"] = env
    return root / "results"

"""MDFL and BiGAN at the paper's scale on one GPU: train the ``paper`` profiles, score the test split.

The paper trains on Nordland's four seasons × 16,885 frames at 64×64×3 (its test: the last 1000
frames of each season). This script reproduces that *scale* self-contained — no download: a
procedural four-season route of 16,885 + 1000 places (:func:`seasonal_route`), or with
``--nordland DIR`` the real summer/winter frames of ``../shared/data/nordland_64x32_dev`` (the
paper's split scaled to what that folder has). It trains each method's ``paper`` profile on the
training places, describes the test places, matches every season pair with SeqSLAM and prints,
per method: training time, time per epoch, descriptor time per image, mean AUC over pairs and the
validation-slice diagnostics. It refuses to claim GPU figures on a CPU: without CUDA it runs only
``--reduced`` (a few hundred places, one epoch) — the form the test suite runs.

    python tests/gpu/paper_profile.py                 # on a GPU machine: the full figures
    python tests/gpu/paper_profile.py --reduced       # anywhere: the pipeline, in seconds
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from itertools import combinations

import numpy as np
import torch

from vprbench.engine.config import _split as method_list  # the --methods list of vprbench run (commas inside [] kept)
from vprbench.engine.config import split_variant
from vprbench.scoring.distances import pairwise_distances
from vprbench.scoring.cell_scoring import evaluate_cell
from vprbench.scoring.settings import CellSettings
from vprbench.scoring.ground_truth import GroundTruth
from vprbench.scoring.matching import SeqSLAMConfig
from vprbench.plugins.method import TrainSet
from vprbench.plugins.method_registry import create_method

SEASONS = ("spring", "summer", "fall", "winter")
#: What the full form trains: the paper's two methods and MDFL with the terms beyond the paper, at
#: the weights of the first grid (0.3, 1). The weights chosen on validation since are larger
#: (``vprbench.methods.mdfl.config.PICKED_WEIGHTS``, experiments/mdfl-weights/README.md#picked);
#: this GPU form was not re-sized for them.
METHODS = ("mdfl", "bigan", "mdfl[w_adv=0.3]", "mdfl[w_place=1]", "mdfl[w_adv=0.3,w_place=1]")
PAPER_TRAIN, PAPER_TEST = 16_885, 1_000


def seasonal_route(n_places: int, seed: int = 0) -> np.ndarray:
    """``(4, n_places, 64, 64, 3)`` uint8: a smooth procedural route under four seasons.

    Each place is a low-frequency colour field interpolated along the route (neighbouring places
    look alike, as frames of a drive do) plus place-specific detail; each season applies its own
    colour gain and offset, a seasonal texture (snow speckle in winter, foliage noise in summer)
    and per-frame noise, so the condition changes appearance while the place stays the same.
    """
    rng = np.random.default_rng(seed)
    g = torch.Generator().manual_seed(seed)
    knots = torch.rand(n_places // 8 + 2, 3, 8, 8, generator=g)
    t = torch.linspace(0, len(knots) - 1.001, n_places)
    i0, w = t.floor().long(), (t - t.floor()).view(-1, 1, 1, 1)
    coarse = knots[i0] * (1 - w) + knots[i0 + 1] * w  # (P, 3, 8, 8), smooth along the route
    detail = torch.rand(n_places, 3, 16, 16, generator=g)
    base = torch.nn.functional.interpolate(coarse, size=64, mode="bilinear", align_corners=False) * 0.75 + \
        torch.nn.functional.interpolate(detail, size=64, mode="bilinear", align_corners=False) * 0.25
    gains = torch.tensor([[1.0, 1.1, 0.9], [0.9, 1.2, 0.8], [1.2, 0.9, 0.6], [1.1, 1.1, 1.2]])
    offsets = torch.tensor([0.05, 0.0, 0.05, 0.25])
    out = np.empty((4, n_places, 64, 64, 3), dtype=np.uint8)
    for s in range(4):
        img = base * gains[s].view(1, 3, 1, 1) + offsets[s]
        texture = torch.rand(n_places, 1, 64, 64, generator=g)
        if s == 3:  # winter: snow speckle
            img = torch.where(texture > 0.8, torch.full_like(img, 0.95), img)
        elif s == 1:  # summer: foliage noise
            img = img + 0.1 * (texture - 0.5)
        img = img + 0.03 * torch.randn(img.shape, generator=g)
        out[s] = (img.clamp(0, 1) * 255).round().byte().permute(0, 2, 3, 1).numpy()
    del rng
    return out


def nordland_frames(folder: str) -> tuple[np.ndarray, tuple[str, ...]]:
    """``(2, N, 64, 64, 3)`` uint8 summer/winter frames of a nordland_64x32_dev-style folder."""
    import cv2
    from natsort import natsorted
    from pathlib import Path

    seasons = ("summer", "winter")
    stacks = []
    for s in seasons:
        files = natsorted((Path(folder) / s).glob("*.png"))
        stacks.append(np.stack([cv2.resize(cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB), (64, 64),
                                           interpolation=cv2.INTER_AREA) for f in files]))
    return np.stack(stacks), seasons


def score(method, frames: np.ndarray, names: tuple[str, ...], test: slice, matcher: SeqSLAMConfig) -> dict:
    """Mean SeqSLAM AUC over season pairs on the test places (first-named season = reference)."""
    t0 = time.perf_counter()
    desc = [method.describe(frames[s, test]) for s in range(len(names))]
    n_described = sum(len(d) for d in desc)
    ms = 1000 * (time.perf_counter() - t0) / n_described
    aucs = {}
    for a, b in combinations(range(len(names)), 2):
        D = pairwise_distances(desc[a], desc[b], method.metric)
        rows, _ = evaluate_cell(D, GroundTruth.aligned(len(desc[a]), len(desc[b]), 1), CellSettings(matcher))
        aucs[f"{names[a]}-{names[b]}"] = rows["seqslam"]["auc"]
    return {"mean_auc": float(np.mean(list(aucs.values()))), "auc": aucs, "describe_ms_per_image": ms}


def run(reduced: bool, device: str, nordland: str | None, methods: tuple[str, ...], seed: int = 0) -> dict:
    if nordland:
        frames, names = nordland_frames(nordland)
        n_test = PAPER_TEST if not reduced else 60
        n_train = frames.shape[1] - n_test if not reduced else 200
        frames = frames[:, -(n_train + n_test):]
    else:
        n_train, n_test = (PAPER_TRAIN, PAPER_TEST) if not reduced else (160, 40)
        frames, names = seasonal_route(n_train + n_test, seed), SEASONS
    train_frames = frames[:, :n_train].reshape(-1, 64, 64, 3)
    labels = np.repeat(np.arange(len(names)), n_train)
    places = np.tile(np.arange(n_train), len(names))
    train = TrainSet(train_frames, labels, list(names), places, "paper-profile")
    matcher = SeqSLAMConfig(ds=10 if not reduced else 4)
    report = {"device": device, "reduced": reduced, "data": nordland or "procedural four-season route",
              "train_places": n_train, "test_places": n_test, "conditions": list(names), "methods": {}}
    for name in methods:
        base, own = split_variant(name)  # e.g. mdfl[w_adv=0.3,w_place=1]
        params = {"profile": "paper", **own}
        if reduced:
            params.update({"epochs": 1, "batch_size": 32})
        method = create_method(base, params, device=device, seed=seed)
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        fit = method.fit(train)
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        seconds = time.perf_counter() - t0
        epochs = [row.get("seconds", float("nan")) for row in fit.log]
        result = {"fit_seconds": seconds, "epochs": len(epochs), "seconds_per_epoch": float(np.mean(epochs)),
                  **score(method, frames, names, slice(n_train, n_train + n_test), matcher),
                  "validation": (fit.diagnostics or {}).get("validation"),
                  "probes": {k: v for k, v in (fit.diagnostics or {}).items() if k.startswith("probe_")}}
        report["methods"][name] = result
        print(f"{name}: trained {result['epochs']} epochs in {seconds:.1f} s ({result['seconds_per_epoch']:.2f} s/epoch), "
              f"describe {result['describe_ms_per_image']:.3f} ms/image, mean SeqSLAM AUC {result['mean_auc']:.3f} "
              f"over {len(result['auc'])} pairs", flush=True)
    return report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--reduced", action="store_true", help="a few hundred places and one epoch (runs on a CPU)")
    p.add_argument("--nordland", metavar="DIR", help="use real summer/winter frames (e.g. ../shared/data/nordland_64x32_dev)")
    p.add_argument("--methods", default=",".join(METHODS),
                   help=f"comma-separated methods and variants, as vprbench run --methods (default: {','.join(METHODS)})")
    p.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    args = p.parse_args(argv)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cpu" and not args.reduced:
        print("paper_profile: CUDA is not available here; the full paper-scale figures need a GPU. "
              "Run with --reduced for the CPU form.", file=sys.stderr)
        return 2
    report = run(args.reduced, device, args.nordland, tuple(method_list(args.methods)))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2, default=float)
    print(json.dumps(report, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())

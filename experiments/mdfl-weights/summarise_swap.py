"""The swap sweep's table: validation AUC and condition probes per candidate, and each candidate's
paired difference to the paper's MDFL over the seeds both ran (validation slices only).

    python experiments/mdfl-weights/summarise_swap.py experiments/mdfl-weights/mdfl_swap_synthetic_weather.jsonl

The rows are what ``experiments/mdfl-weights/choose_mdfl_weights.py`` writes (one per fit). A fit
records the validation slice's mean SeqSLAM AUC only, not its per-query outcomes, so the interval
cannot resample queries as the report's (``vprbench/report/intervals.py``) does: it is the paired
t-interval over seeds of ``AUC(candidate, s) − AUC(paper, s)`` (95 %, printed from 3 seeds on; with
2 seeds the spread alone), "within noise" when it contains 0.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

#: two-sided 95 % t quantiles by degrees of freedom (scipy-free)
T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262}


def paired(diffs: np.ndarray) -> str:
    """``mean [low, high]`` of paired differences (t over seeds), or ``mean (n=2: a / b)``."""
    if len(diffs) >= 3:
        half = T975[len(diffs) - 1] * diffs.std(ddof=1) / np.sqrt(len(diffs))
        lo, hi = diffs.mean() - half, diffs.mean() + half
        return f"{diffs.mean():+.3f} [{lo:+.3f}, {hi:+.3f}]" + (" within noise" if lo <= 0 <= hi else "")
    return f"{diffs.mean():+.3f} (seeds: " + " / ".join(f"{d:+.3f}" for d in diffs) + ")"


def without_swap(candidate: str) -> str:
    """The candidate with its ``w_swap=…`` removed (``"paper"`` if nothing is left)."""
    rest = [kv for kv in candidate.split(",") if kv and not kv.startswith("w_swap=") and kv != "paper"]
    return ",".join(rest) or "paper"


def diff_to(by: dict, cand: str, base: str, seeds: list[int]) -> str:
    both = [s for s in seeds if (base, s) in by]
    if cand == base or not both:
        return "—"
    return paired(np.array([by[cand, s]["val_auc"] - by[base, s]["val_auc"] for s in both]))


def fmt(values: list) -> str:
    return " / ".join("—" if v is None else f"{v:.3f}" for v in values)


def main(path: Path) -> None:
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    for ds in sorted({r["dataset"] for r in rows}):
        mine = [r for r in rows if r["dataset"] == ds]
        by = {(r["candidate"], r["seed"]): r for r in mine}
        cands = list(dict.fromkeys(r["candidate"] for r in mine))
        pixels = sorted({round(r["val_pixels"], 3) for r in mine if r["val_pixels"] is not None})
        chance = sorted({round(r.get("grouped_probe_chance") or r["probe_chance"], 3) for r in mine})
        print(f"## {ds} (raw pixels on the same validation frames: {pixels}; probe chance {chance})\n")
        print("| candidate | seeds | validation AUC per seed | mean | minus the paper's MDFL, paired | "
              "minus the same without w_swap, paired | condition from z_G, disjoint places | from z_C | s/fit |")
        print("|---|---|---|---:|---|---|---|---|---:|")
        for cand in cands:
            seeds = sorted(s for c, s in by if c == cand)
            auc = [by[cand, s]["val_auc"] for s in seeds]
            diff = diff_to(by, cand, "paper", seeds)
            swap = diff_to(by, cand, without_swap(cand), seeds) if "w_swap=" in cand else "—"
            g = [by[cand, s].get("grouped_probe_z_G") for s in seeds]
            c = [by[cand, s].get("grouped_probe_z_C") for s in seeds]
            secs = np.mean([by[cand, s]["fit_seconds"] for s in seeds])
            print(f"| {cand} | {','.join(map(str, seeds))} | {fmt(auc)} | {np.mean(auc):.3f} | {diff} | {swap} | "
                  f"{fmt(g)} | {fmt(c)} | {secs:.0f} |")
        print()


if __name__ == "__main__":
    main(Path(sys.argv[1]))

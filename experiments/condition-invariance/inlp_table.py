"""The tables of docs/condition-invariance.md ("Measured"): per method, its condition probe, the INLP
fit of its ``[remove_condition=inlp]`` variant and the AUC change that removal brings, from run
folders that ``vprbench report RUN --against <each base method>`` has written tables into.

    python experiments/condition-invariance/inlp_table.py RUN [RUN ...]

One table per dataset, over every run given (a method that several runs score: the first one's). "probe": the run's condition probe of the training sample (mean over seeds;
each seed in brackets); "INLP": directions removed and the held-out probe before → after (every
seed); AUC: mean over seeds ± sd [95 % interval] (the report's Table 1); Δ: the variant minus its
base method, paired (the same query draws, seeds resampled), from the report's ablation or
``paired_vs_<base>`` table. Reads files only.
"""
from __future__ import annotations

import csv
import json
import sys
from pathlib import Path


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _base(method: str) -> str | None:
    """``mdfl[w_place=30,remove_condition=inlp]`` → ``mdfl[w_place=30]``; None for a method without INLP."""
    if "remove_condition=inlp" not in method:
        return None
    name, _, opts = method.partition("[")
    rest = [o for o in opts.rstrip("]").split(",") if o and o != "remove_condition=inlp"]
    return f"{name}[{','.join(rest)}]" if rest else name


def _auc(tables: Path, matcher: str) -> dict[tuple[str, str], str]:
    out = {}
    for r in _rows(tables / f"table1_auc_{matcher}.csv"):
        n = int(r["n"])
        sd = f" ± {float(r['std']):.3f}" if n > 1 else ""
        out[(r["dataset"], r["method"])] = f"{float(r['mean']):.3f}{sd} [{float(r['ci_low']):.3f}, {float(r['ci_high']):.3f}]"
    return out


def _delta(tables: Path, matcher: str) -> dict[tuple[str, str], str]:
    """(dataset, variant) → its paired difference from its base method."""
    out = {}
    for path in sorted(tables.glob(f"ablation_*_{matcher}.csv")) + sorted(tables.glob(f"paired_vs_*_{matcher}.csv")):
        for r in _rows(path):
            if _base(r["method"]) == r["against"]:
                word = {"better": " better", "worse": " worse"}.get(r["verdict"], " within noise")
                out[(r["dataset"], r["method"])] = (f"{float(r['difference']):+.3f} [{float(r['ci_low']):+.3f}, "
                                                    f"{float(r['ci_high']):+.3f}]{word}")
    return out


def tables(runs: list[Path]) -> str:
    """One Markdown table per dataset over every run given (a dataset several runs score: one table)."""
    auc: dict[str, dict] = {"seqslam": {}, "single": {}}
    delta: dict[str, dict] = {"seqslam": {}, "single": {}}
    probes: dict[tuple[str, str], list] = {}
    fits: dict[tuple[str, str], list] = {}
    chance: dict[str, float] = {}
    sources: dict[str, list[str]] = {}
    for run in runs:
        record = json.loads((run / "run.json").read_text())
        for m in ("seqslam", "single"):
            auc[m].update(_auc(run / "tables", m))
            delta[m].update(_delta(run / "tables", m))
        for key, entry in record["methods"].items():
            dataset, _, method = key.partition("/")
            method = method.split("@seed")[0]
            if (dataset, method) in probes and run.name not in sources[dataset][-1]:
                continue  # scored by an earlier run given: that one's
            diag = entry.get("diagnostics") or {}
            probes.setdefault((dataset, method), []).append(diag.get("condition_probe"))
            chance[dataset] = diag.get("condition_probe_chance", chance.get(dataset))
            if diag.get("inlp"):
                fits.setdefault((dataset, method), []).append(diag["inlp"])
            label = f"`{run.name}` (code at {record.get('git_commit', '?')[:7]})"
            if label not in sources.setdefault(dataset, []):
                sources[dataset].append(label)
    lines = []
    for dataset in dict.fromkeys(d for d, _ in probes):
        lines += [f"**{dataset}** (runs {', '.join(sources[dataset])})", "",
                  f"| method | probe (chance {chance[dataset]:.3f}) | INLP: removed, held-out probe before → after | "
                  "AUC SeqSLAM | AUC single | Δ SeqSLAM from inlp | Δ single from inlp |",
                  "|:---|---:|:---|---:|---:|:---|:---|"]
        for (d, method), values in probes.items():
            if d != dataset:
                continue
            known = [v for v in values if v is not None]
            probe = f"{sum(known) / len(known):.3f}" + (f" ({' / '.join(f'{v:.3f}' for v in known)})" if len(known) > 1 else "")
            inlp = "; ".join(f"{f['rank_removed']}, {f['probe_history'][0]:.3f} → {f['probe_after']:.3f}"
                             for f in fits.get((d, method), []) if f.get("probe_after") is not None)
            lines.append(f"| {method} | {probe} | {inlp} | {auc['seqslam'].get((d, method), 'n/a')} | "
                         f"{auc['single'].get((d, method), 'n/a')} | {delta['seqslam'].get((d, method), '')} | "
                         f"{delta['single'].get((d, method), '')} |")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    print(tables([Path(p) for p in sys.argv[1:]]))

"""The swap-term tables of docs/condition-invariance.md: the MDFL variants (the paper's, + place term,
+ swap term, + both) beside raw pixels, from run folders that ``vprbench report RUN --against
seqslam-sad,mdfl,mdfl[w_place=30]`` has written tables into.

    python experiments/condition-invariance/swap_table.py RUN [RUN ...]

Per run: each method's condition probe (mean over seeds; each seed), the fit's grouped probes of the
condition from ``z_G`` and from ``z_C`` (each seed), and its AUC (mean ± sd over seeds [95 %
interval], the report's Table 1); then the paired differences (the same query draws, seeds
resampled) of the swap variants against the paper's MDFL, raw pixels and MDFL + place. Reads files only.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from inlp_table import _auc, _rows  # noqa: E402 - the script's neighbour (run from this folder or with its path)

PAIRS = [("mdfl[w_swap=1]", "mdfl"), ("mdfl[w_swap=1]", "seqslam-sad"),
         ("mdfl[w_swap=1,w_place=30]", "mdfl"), ("mdfl[w_swap=1,w_place=30]", "seqslam-sad"),
         ("mdfl[w_swap=1,w_place=30]", "mdfl[w_place=30]"), ("mdfl[w_place=30]", "mdfl"),
         ("mdfl[w_place=30]", "seqslam-sad"), ("seqslam-sad", "mdfl")]


def _f(value) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def table(run: Path) -> str:
    record = json.loads((run / "run.json").read_text())
    auc = {m: _auc(run / "tables", m) for m in ("seqslam", "single")}
    probes: dict[tuple[str, str], list] = {}
    for key, entry in record["methods"].items():
        dataset, _, method = key.partition("/")
        probes.setdefault((dataset, method.split("@seed")[0]), []).append(entry.get("diagnostics") or {})
    lines = []
    for dataset in dict.fromkeys(d for d, _ in probes):
        lines += [f"**{dataset}** (run `{run.name}`, code at {record.get('git_commit', '?')[:7]})", "",
                  "| method | probe | probe z_G / z_C (fit's grouped, each seed) | AUC SeqSLAM | AUC single |",
                  "|:---|---:|:---|---:|---:|"]
        for (d, method), diags in probes.items():
            if d != dataset:
                continue
            p = [x["condition_probe"] for x in diags if x.get("condition_probe") is not None]
            probe = f"{sum(p) / len(p):.3f}" + (f" ({' / '.join(f'{v:.3f}' for v in p)})" if len(p) > 1 else "")
            zs = ", ".join(f"{_f(x.get('condition_probe_from_z_G'))} / {_f(x.get('condition_probe_from_z_C'))}"
                           for x in diags if "condition_probe_from_z_G" in x)
            lines.append(f"| {method} | {probe} | {zs} | {auc['seqslam'].get((d, method), 'n/a')} | "
                         f"{auc['single'].get((d, method), 'n/a')} |")
        lines += ["", "| row − against | SeqSLAM | single |", "|:---|:---|:---|"]
        paired = {}
        for m in ("seqslam", "single"):
            for path in sorted((run / "tables").glob(f"paired_vs_*_{m}.csv")):
                for r in _rows(path):
                    if r["dataset"] == dataset:
                        word = {"better": " better", "worse": " worse"}.get(r["verdict"], " within noise")
                        paired[(r["method"], r["against"], m)] = (f"{float(r['difference']):+.3f} [{float(r['ci_low']):+.3f}, "
                                                                  f"{float(r['ci_high']):+.3f}]{word}")
        for row, against in PAIRS:
            if (row, against, "seqslam") in paired:
                lines.append(f"| {row} − {against} | {paired[(row, against, 'seqslam')]} | "
                             f"{paired.get((row, against, 'single'), '')} |")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    print("\n".join(table(Path(p)) for p in sys.argv[1:]))

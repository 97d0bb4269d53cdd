"""The training-diagnostics table of the learned methods: validation AUC beside raw pixels, linear
probes of the condition, reconstruction against its baselines (training frames only).
"""
from __future__ import annotations

import pandas as pd

from vprbench.report.tables.common import Table, fmt_cell, fmt_quantity
from vprbench.store.run_reader import RunSet
from vprbench.store.run_record import read_diagnostics
from vprbench.store.run_tables import read_training_log

DIAGNOSTIC_COLUMNS = {
    "val_auc": "val AUC (SeqSLAM)", "val_pixels": "val AUC raw pixels", "probe_z_G": "probe z_G",
    "probe_z_C": "probe z_C", "probe_z": "probe descriptor (BiGAN, cnn-gem)", "chance": "probe chance",
    "recon_mse": "recon MSE", "recon_const": "const image", "recon_cond_mean": "cond. mean image",
    "fit_seconds": "fit s",
}


def diagnostics_table(rs: RunSet) -> Table | None:
    """Training diagnostics of the learned methods (training frames only), mean ± std over seeds:
    retrieval on the validation slice beside raw pixels, linear probes of the condition, the last
    epoch's reconstruction error beside the constant and per-condition-mean images, fit time."""
    learned = rs.methods[(rs.methods["status"] == "ok") & rs.methods["learned"].astype(str).str.lower().isin(["true", "1"])]
    records = []
    for r in learned.itertuples():
        run = rs.run(r.run_id)
        d = read_diagnostics(run.diagnostics_path(r.dataset, r.base_method, r.seed))
        log_path = run.training_path(r.dataset, r.base_method, r.seed)
        last = read_training_log(log_path).iloc[-1].to_dict() if log_path.is_file() else {}
        val = d.get("validation") or {}
        records.append({"dataset": r.dataset, "method": r.method, "seed": r.seed,
                        "val_auc": val.get("auc_seqslam"), "val_pixels": val.get("pixels_auc_seqslam"),
                        "probe_z_G": d.get("probe_condition_from_z_G"), "probe_z_C": d.get("probe_condition_from_z_C"),
                        "probe_z": d.get("probe_condition_from_z"), "chance": d.get("probe_chance"),
                        "recon_mse": last.get("recon_mse"), "recon_const": last.get("recon_const"),
                        "recon_cond_mean": last.get("recon_cond_mean"), "fit_seconds": r.fit_seconds})
    if not records:
        return None
    data = pd.DataFrame(records)
    cols = [c for c in DIAGNOSTIC_COLUMNS if pd.to_numeric(data[c], errors="coerce").notna().any()]
    if cols == ["fit_seconds"] or not cols:  # runs written before diagnostics existed: nothing to show
        return None
    data[cols] = data[cols].apply(pd.to_numeric, errors="coerce")
    agg = data.groupby(["dataset", "method"], sort=False)[cols].agg(["mean", "std", "count"])
    index = [f"{rs.labels.get(m, m)} — {d}" for d, m in agg.index]
    display = pd.DataFrame("", index=index, columns=[DIAGNOSTIC_COLUMNS[c] for c in cols], dtype=object)
    for i, key in enumerate(agg.index):
        for c in cols:
            mean, std, n = agg.loc[key, (c, "mean")], agg.loc[key, (c, "std")], agg.loc[key, (c, "count")]
            display.iat[i, cols.index(c)] = (fmt_quantity(mean) if c == "fit_seconds" else
                                             fmt_cell(mean, 0.0 if pd.isna(std) else std, int(n), False))
    best = pd.DataFrame(False, index=display.index, columns=display.columns)
    notes = ["Computed on training frames only. val AUC: mean SeqSLAM AUC over condition pairs on the validation "
             "slice (the last share of the training places, held out of training) — the score defaults are chosen "
             "on; raw pixels: SeqSLAM's SAD descriptor on the same frames. probe: 5-fold cross-validated accuracy "
             "of a linear classifier predicting the condition from that code (chance: the largest class share); "
             "near 1 from z_G means the 'condition-invariant' part still carries the condition. recon MSE: "
             "per-pixel MSE of decode(encode(x)) on a fixed probe of training frames, last epoch, beside "
             "predicting the constant mean grey image or each condition's mean image."]
    return Table("training_diagnostics", "Training diagnostics (training frames only; mean ± std over seeds)",
                 display, best, data, notes)

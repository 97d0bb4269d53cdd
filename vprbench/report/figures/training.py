"""Training figures of the learned methods: every logged term per epoch, and the images a method drew
at the end of training (feature swap, reconstruction).
"""
from __future__ import annotations


import math
from pathlib import Path

from matplotlib.figure import Figure as MplFigure

from vprbench.store.run_format import safe_name
from vprbench.store.run_reader import RunSet
from vprbench.store.run_record import read_diagnostics
from vprbench.store.run_tables import read_training_log
from vprbench.report.figures.common import LINESTYLES, Figure, grid_shape, panels, save_figure


def training_figure(rs: RunSet, method: str, out: Path, colors: dict[str, str],
                    formats: tuple[str, ...]) -> Figure | None:
    """Every logged term of one learned method per epoch: a panel per term, a line per
    dataset × run (line style and marker tell them apart; the colour is the method's)."""
    rows = rs.methods[(rs.methods["method"] == method) & (rs.methods["status"] == "ok")]
    logs = []
    for r in rows.itertuples():
        path = rs.run(r.run_id).training_path(r.dataset, r.base_method, r.seed)
        if path.is_file():
            name = (r.dataset + (f", run {r.run_id}" if len(rs.runs) > 1 else "")
                    + (f", seed {r.seed}" if rows["seed"].nunique() > 1 else ""))
            logs.append((name, read_training_log(path)))
    terms = list(dict.fromkeys(c for _, log in logs for c in log.columns
                               if c not in ("epoch", "seconds")))
    if not terms:
        return None
    nrows, ncols = grid_shape(len(terms))
    fig, axes = panels(nrows, ncols, panel=(2.4, 1.7), left=0.7, top=0.7, gap=0.75,
                        bottom=0.55 + (0.2 * math.ceil(len(logs) / 3) if len(logs) > 1 else 0))
    markers = ["o", "s", "^", "D", "v"]
    xlim = _epoch_limits(axes[0], logs)
    for ax, term in zip(axes, terms):
        for i, (name, log) in enumerate(logs):
            if term in log:
                ax.plot(log["epoch"], log[term], color=colors[method], ms=3, lw=1.2,
                        marker=markers[i % len(markers)], ls=LINESTYLES[i % len(LINESTYLES)],
                        label=name)
        ax.set_xlim(xlim)  # every panel the same epochs (as shared x axes would, without their cost)
        ax.set_title(term, fontsize=9)
        ax.grid(alpha=0.3)
        ax.xaxis.get_major_locator().set_params(integer=True, nbins=5)
        ax.yaxis.get_major_locator().set_params(nbins=4)  # fewer ticks: less to draw
        ax.tick_params(labelbottom=True)  # every panel readable on its own
    for ax in axes[len(terms):]:
        ax.set_visible(False)
    for ax in axes[max(0, len(terms) - ncols):len(terms)]:  # lowest panel of each column
        ax.set_xlabel("epoch")
    if len(logs) > 1:
        fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", fontsize=8,
                   ncols=min(len(logs), 3), frameon=False, bbox_to_anchor=(0.5, 0.0))
    title = f"Training log — {rs.labels.get(method, method)}"
    fig.suptitle(title + (f" on {logs[0][0]}" if len(logs) == 1 else ""), fontsize=10)
    name = f"training_{safe_name(method)}"
    seconds = [f"{n}: {log['seconds'].sum():.0f} s" for n, log in logs if "seconds" in log]
    caption = ("Every term the method logged, per epoch"
               + (", one line per dataset and run" if len(logs) > 1 else "") + "."
               + (f" Training wall time: {'; '.join(seconds)}." if seconds else ""))
    return Figure(name, title, caption, save_figure(fig, out, name, formats))


def _epoch_limits(ax, logs) -> tuple[float, float]:
    """The x limits (epochs) shared x axes would give every panel — every log's epochs, made
    non-singular, with the axes' margins, as matplotlib autoscales them — without the cost that
    shared axes add to every panel's drawing (each one measures its siblings' tick labels)."""
    import numpy as np

    epochs = np.concatenate([log["epoch"].to_numpy(dtype=float) for _, log in logs])
    locator = ax.xaxis.get_major_locator()
    lo, hi = locator.nonsingular(float(epochs.min()), float(epochs.max()))
    margin = ax.margins()[0] * (hi - lo)
    return locator.view_limits(lo - margin, hi + margin)


DIAGNOSTIC_IMAGES = {
    "swap": ("Feature swap", "Columns: the same validation places. Rows: condition A frames, condition B frames, "
             "decode(z of A), decode(z_G of A with z_C of B), decode(z of B), decode(z_G of B with z_C of A). If z_C "
             "held the condition and z_G the place, rows 4 and 6 would show A's place in B's condition and back."),
    "reconstruction": ("Reconstruction", "Pairs of rows per condition: validation frames, then G(E(x)). "
                       "A code that carries the place decodes to the same scene."),
}


def diagnostic_image_figures(rs: RunSet, out: Path, formats: tuple[str, ...]) -> list[Figure]:
    """The images a learned method drew at the end of training (swap, reconstruction), for its
    first seed on each dataset, shown with a caption that says what each row is."""
    import matplotlib.image as mpimg

    made = []
    rows = rs.methods[(rs.methods["status"] == "ok") & rs.methods["learned"].astype(str).str.lower().isin(["true", "1"])]
    for r in rows.drop_duplicates(["dataset", "method"]).itertuples():
        path = rs.run(r.run_id).diagnostics_path(r.dataset, r.base_method, r.seed)
        diagnostics = read_diagnostics(path)
        for key, (what, caption) in DIAGNOSTIC_IMAGES.items():
            name = diagnostics.get(f"{key}_image")
            image_path = path.with_name(name) if isinstance(name, str) else None
            if image_path is None or not image_path.is_file():
                continue
            image = mpimg.imread(image_path)
            h, w = image.shape[:2]
            fig = MplFigure(figsize=(max(3.0, w / 60), h / 60 + 0.5))
            ax = fig.add_axes((0, 0, 1, h / 60 / (h / 60 + 0.5)))
            ax.imshow(image, interpolation="nearest")
            ax.set_axis_off()
            title = f"{what} — {rs.labels.get(r.method, r.method)}, {r.dataset}" + (f", seed {r.seed}" if r.seed else "")
            fig.suptitle(title, fontsize=9, y=0.98)
            fname = f"{key}_{safe_name(r.dataset)}_{safe_name(r.method)}"
            made.append(Figure(fname, title, caption, save_figure(fig, out, fname, formats)))
    return made

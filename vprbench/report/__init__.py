"""``vprbench report``: tables, figures and one HTML page from finished run folders.

Run folders are read, validated and merged by :mod:`vprbench.store.run_reader`. Then, in the order
the data flows: :mod:`.paper` (the paper's published Table 1), :mod:`.intervals` (bootstrap
intervals), :mod:`.tables` (pandas tables, one family per module), :mod:`.render` (Markdown,
LaTeX, HTML, CSV), :mod:`.figures` (matplotlib, one family per module), :mod:`.examples`
(qualitative strips), :mod:`.html` (``report.html``) and :mod:`.cli` (arguments and entry point). The report reads files only:
it never recomputes descriptors or matches, and never opens a dataset (the example strips' frames are
thumbnails the run stored, :mod:`vprbench.store.thumbnails`).

May import: :mod:`vprbench.store`, :mod:`vprbench.scoring` (the bootstrap's AUC) and the foundation;
never the plugin registries nor the engine (``tests/test_architecture.py`` checks it).
"""

"""``vprbench report``: tables, figures and one HTML page from finished run folders.

Modules, in the order the data flows: :mod:`.load` (read, validate, merge run folders),
:mod:`.paper` (the paper's published Table 1), :mod:`.tables` (pandas tables),
:mod:`.render` (Markdown, LaTeX, HTML, CSV), :mod:`.figures` (matplotlib), :mod:`.html`
(``report.html``) and :mod:`.cli` (arguments and entry point). The report reads files only:
it never recomputes descriptors or matches.
"""

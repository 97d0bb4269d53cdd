"""Public datasets fetched, checked and laid out for vprbench (``vprbench datasets download NAME``).

:mod:`.catalogue` lists them (pure data: sources, digests, licences, layouts); :mod:`.fetch`
downloads one file over HTTP with resume; :mod:`.archive` unpacks zip/tar archives whose members
all stay inside their folder; :mod:`.convert` turns the publishers' archives into the layouts
vprbench reads; :mod:`.install` does the whole, all or nothing, under the data root;
:mod:`.catalogue_kinds` opens an installed dataset by name (``vprbench run --datasets gardens-point``).
Sources and checksums: ``docs/datasets-download.md``.
"""

"""Store: what is on disk, written safely and read back with suspicion.

Atomic writes, locks and file digests (:mod:`.atomic`), the content-addressed cache of frames,
descriptors and checkpoints (:mod:`.cache`), the run-folder format (:mod:`.run_format`), its
writer (:mod:`.run_writer`) and its reader and merger (:mod:`.run_reader`, which checks ``run.json``
with :mod:`.run_record` and the tables' values with :mod:`.run_tables`), provenance of a run
(:mod:`.provenance`) and descriptor files in and out (:mod:`.descriptor_files`, HDF5 and NumPy).

May import: :mod:`vprbench.scoring` (the ground truth and metric types it writes) and the
foundation modules. Nothing above it: the store knows files, not methods or runs in progress.
"""

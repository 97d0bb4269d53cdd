"""Scoring: the numerics that turn descriptors into a cell's numbers — no files, no models.

Distances between descriptors (:mod:`.distances`), SeqSLAM and single-image matching, dense
(:mod:`.matching`) and in bounded memory (:mod:`.seqslam_tiled`, :mod:`.tiled_plan`,
:mod:`.tiled_ops`), exact k-NN (:mod:`.knn`), ground truth (:mod:`.ground_truth`), PR curves and
metrics (:mod:`.metrics`), the list of matchers and metrics (:mod:`.metric_columns`), condition-pair
labels (:mod:`.pairs`) and scoring one cell end to end (:mod:`.cell_scoring`). Plain arrays in, plain
arrays and dataclasses out.

May import: NumPy, SciPy, torch (as a numeric library only), and the foundation modules
(:mod:`vprbench.errors`, :mod:`vprbench.params`, :mod:`vprbench.progress`). Nothing above it.
"""

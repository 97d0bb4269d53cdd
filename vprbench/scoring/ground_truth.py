"""Ground truth of a (reference, query) traversal pair over their test frames.

Three kinds: index-aligned with a tolerance in frames, per-frame positions with a
radius, or an explicit list of true references per query (VPR-Bench ``ground_truth_new.npy``,
VPR_Tutorial ``GThard``). All become the same thing: for each query, the sorted array of reference
indices that are true matches (indices local to the test split).

Optionally a ground truth also has **soft** references per query (VPR_Tutorial's ``GTsoft`` minus
``GThard``: near the place, but not close enough to be required): a best match that falls on one is
"don't care", counted neither as a true nor as a false positive (see :mod:`vprbench.scoring.metrics`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class GroundTruth:
    """True reference indices per query.

    Attributes:
        matches: one sorted int64 array per query (may be empty: the query has no true match).
        n_ref: number of reference frames.
        kind: ``"aligned"``, ``"positions"`` or ``"explicit"`` (for the run record).
        soft: ``None``, or one sorted int64 array per query of "don't care" references (never
            overlapping ``matches``): a best match there is neither a true nor a false positive.
    """

    matches: list[np.ndarray]
    n_ref: int
    kind: str = "explicit"
    soft: list[np.ndarray] | None = None

    @property
    def n_query(self) -> int:
        return len(self.matches)

    @property
    def has_match(self) -> np.ndarray:
        """``(n_query,)`` bool: the query has at least one true reference."""
        return np.array([len(m) > 0 for m in self.matches], dtype=bool)

    def is_correct(self, best_ref: np.ndarray) -> np.ndarray:
        """``(n_query,)`` bool: ``best_ref[q]`` is a true match of query ``q`` (``-1`` never is)."""
        best_ref = np.asarray(best_ref)
        out = np.zeros(self.n_query, dtype=bool)
        for q, (m, r) in enumerate(zip(self.matches, best_ref)):
            if r >= 0 and len(m):
                i = np.searchsorted(m, r)
                out[q] = i < len(m) and m[i] == r
        return out

    def is_soft(self, best_ref: np.ndarray) -> np.ndarray:
        """``(n_query,)`` bool: ``best_ref[q]`` is one of query ``q``'s soft ("don't care") references."""
        out = np.zeros(self.n_query, dtype=bool)
        if self.soft is None:
            return out
        for q, (m, r) in enumerate(zip(self.soft, np.asarray(best_ref))):
            if r >= 0 and len(m):
                i = np.searchsorted(m, r)
                out[q] = i < len(m) and m[i] == r
        return out

    def hit_in_top_k(self, ranked_refs: np.ndarray) -> np.ndarray:
        """``(n_query,)`` bool: any of ``ranked_refs[q, :K]`` is a true match."""
        return np.array([np.isin(row, m).any() if len(m) else False for row, m in zip(ranked_refs, self.matches)])

    def to_matrix(self) -> np.ndarray:
        """Dense ``(n_ref, n_query)`` bool matrix (for plots and small tests)."""
        mat = np.zeros((self.n_ref, self.n_query), dtype=bool)
        for q, m in enumerate(self.matches):
            mat[m, q] = True
        return mat

    # ----------------------------------------------------------------------------- constructors
    @classmethod
    def aligned(cls, n_ref: int, n_query: int, tolerance: int) -> "GroundTruth":
        """Query ``q`` matches references ``q - tolerance … q + tolerance`` (clipped to the traversal)."""
        matches = [np.arange(max(0, q - tolerance), min(n_ref, q + tolerance + 1), dtype=np.int64) for q in range(n_query)]
        return cls(matches, n_ref, "aligned")

    @classmethod
    def from_positions(cls, ref_pos: np.ndarray, query_pos: np.ndarray, radius: float) -> "GroundTruth":
        """Query matches every reference within ``radius`` (same unit as the positions, e.g. metres).

        Positions are ``(N,)`` (distance along the route) or ``(N, 2|3)`` coordinates.
        """
        ref = np.asarray(ref_pos, dtype=np.float64).reshape(len(ref_pos), -1)
        qry = np.asarray(query_pos, dtype=np.float64).reshape(len(query_pos), -1)
        from scipy.spatial import cKDTree  # here: SciPy loads only where positions are matched

        tree = cKDTree(ref)
        lists = tree.query_ball_point(qry, r=radius)
        return cls([np.array(sorted(ix), dtype=np.int64) for ix in lists], len(ref), "positions")

    @classmethod
    def explicit(cls, lists: list, n_ref: int) -> "GroundTruth":
        return cls([np.unique(np.asarray(m, dtype=np.int64)) for m in lists], n_ref, "explicit")

    @classmethod
    def from_matrices(cls, hard: np.ndarray, soft: np.ndarray | None = None) -> "GroundTruth":
        """From VPR_Tutorial's boolean ``(n_ref, n_query)`` matrices ``GThard`` and ``GTsoft``.

        ``hard[r, q]``: reference ``r`` is a true match of query ``q``. Entries of ``soft`` that are
        not in ``hard`` become the "don't care" references (as ``createPR`` of Schubert et al. 2023
        sets them to the lowest similarity, so that they never count as false positives).
        """
        hard = np.asarray(hard, dtype=bool)
        matches = [np.flatnonzero(hard[:, q]).astype(np.int64) for q in range(hard.shape[1])]
        lists = None
        if soft is not None:
            only_soft = np.asarray(soft, dtype=bool) & ~hard
            lists = [np.flatnonzero(only_soft[:, q]).astype(np.int64) for q in range(hard.shape[1])]
        return cls(matches, hard.shape[0], "matrix", lists)

    def subset(self, ref_idx: np.ndarray, query_idx: np.ndarray) -> "GroundTruth":
        """Restrict to reference indices ``ref_idx`` and queries ``query_idx``, renumbering both."""
        remap = -np.ones(self.n_ref, dtype=np.int64)
        remap[np.asarray(ref_idx)] = np.arange(len(ref_idx))

        def renumber(lists: list[np.ndarray]) -> list[np.ndarray]:
            out = []
            for q in np.asarray(query_idx):
                m = remap[lists[q]]
                out.append(np.sort(m[m >= 0]))
            return out

        return GroundTruth(renumber(self.matches), len(ref_idx), self.kind,
                           None if self.soft is None else renumber(self.soft))

"""Ground truth of a (reference, query) traversal pair over their test frames.

Three kinds, as in DESIGN.md: index-aligned with a tolerance in frames, per-frame positions with a
radius, or an explicit list of true references per query (VPR-Bench ``ground_truth_new.npy``).
All become the same thing: for each query, the sorted array of reference indices that are true
matches (indices local to the test split).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class GroundTruth:
    """True reference indices per query.

    Attributes:
        matches: one sorted int64 array per query (may be empty: the query has no true match).
        n_ref: number of reference frames.
        kind: ``"aligned"``, ``"positions"`` or ``"explicit"`` (for the run record).
    """

    matches: list[np.ndarray]
    n_ref: int
    kind: str = "explicit"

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
        tree = cKDTree(ref)
        lists = tree.query_ball_point(qry, r=radius)
        return cls([np.array(sorted(ix), dtype=np.int64) for ix in lists], len(ref), "positions")

    @classmethod
    def explicit(cls, lists: list, n_ref: int) -> "GroundTruth":
        return cls([np.unique(np.asarray(m, dtype=np.int64)) for m in lists], n_ref, "explicit")

    def subset(self, ref_idx: np.ndarray, query_idx: np.ndarray) -> "GroundTruth":
        """Restrict to reference indices ``ref_idx`` and queries ``query_idx``, renumbering both."""
        remap = -np.ones(self.n_ref, dtype=np.int64)
        remap[np.asarray(ref_idx)] = np.arange(len(ref_idx))
        matches = []
        for q in np.asarray(query_idx):
            m = remap[self.matches[q]]
            matches.append(np.sort(m[m >= 0]))
        return GroundTruth(matches, len(ref_idx), self.kind)

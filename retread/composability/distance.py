"""The paper's pose distance and an exact nearest-neighbour index for it.

d((p, q), (p', q')) = ||p - p'|| + rho,   rho = w * (1 - |q . q'|)

rho is 0 for equal quaternions and for q' = -q (the same rotation), and w for
rotations 180 degrees apart. Because d >= ||p - p'||, a KD-tree over positions
bounds the search: take position neighbours as candidates, re-rank by d, and
accept when the k-th pose distance is no larger than the farthest candidate's
position distance (anything outside the candidates is at least that far).
Rows that fail the check are compared with every sample, vectorised. Exact,
and sub-quadratic in practice.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def rho(q1: np.ndarray, q2: np.ndarray, w: float = 1.0) -> np.ndarray:
    return w * (1.0 - np.abs(np.sum(np.asarray(q1) * np.asarray(q2), axis=-1)))


def pose_distance(p1, q1, p2, q2, w: float = 1.0) -> np.ndarray:
    return np.linalg.norm(np.asarray(p1) - np.asarray(p2), axis=-1) + rho(q1, q2, w)


QUERY_WORKERS = -1  # KD-tree queries on every core (scipy's workers): most of what predict computes
EXHAUSTIVE_CHUNK = 256  # rows compared with every sample at once: 256 x 6000 samples ~ 12 MB per temporary
EXHAUSTIVE_MARGIN = 8  # neighbours beyond k measured exactly after the fast ranking


class PoseIndex:
    def __init__(self, positions: np.ndarray, quats: np.ndarray, w: float = 1.0):
        self.positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        self.quats = np.asarray(quats, dtype=np.float64).reshape(-1, 4)
        self.w = float(w)
        self.tree = cKDTree(self.positions)

    def __len__(self) -> int:
        return len(self.positions)

    def knn(self, positions: np.ndarray, quats: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Exact k nearest neighbours under the pose distance: (distances, indices), each (M, k)."""
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        quats = np.asarray(quats, dtype=np.float64).reshape(-1, 4)
        n = len(self)
        k = min(k, n)
        candidates = min(n, max(4 * k, k + 16))
        pos_dist, idx = self.tree.query(positions, k=candidates, workers=QUERY_WORKERS)
        pos_dist, idx = pos_dist.reshape(len(positions), -1), idx.reshape(len(positions), -1)
        full = pos_dist + rho(self.quats[idx], quats[:, None, :], self.w)
        order = np.argsort(full, axis=1)[:, :k]
        best = np.take_along_axis(full, order, axis=1)
        best_idx = np.take_along_axis(idx, order, axis=1)
        if candidates < n:
            rows = np.flatnonzero(best[:, -1] > pos_dist[:, -1])
            if len(rows):
                best[rows], best_idx[rows] = self.exhaustive(positions[rows], quats[rows], k)
        return best, best_idx

    def exhaustive(self, positions: np.ndarray, quats: np.ndarray, k: int,
                   chunk: int = EXHAUSTIVE_CHUNK) -> tuple[np.ndarray, np.ndarray]:
        """The k nearest by comparing with every sample, a chunk of rows at a time: for the rows the position
        candidates could not settle, vectorised, it beats a ball query per row (Kinova3 predict: 3x). Distances come
        from matrix products, whose rounding (~1e-8 m near zero) can only swap near-ties: the nearest k + margin
        are then measured exactly and re-ranked."""
        n = len(self)
        keep = min(n, k + EXHAUSTIVE_MARGIN)
        squared = np.sum(self.positions**2, axis=1)
        best, best_idx = [], []
        for first in range(0, len(positions), chunk):
            p, q = positions[first:first + chunk], quats[first:first + chunk]
            gap = np.sum(p**2, axis=1)[:, None] + squared[None] - 2.0 * p @ self.positions.T
            d = np.sqrt(np.maximum(gap, 0.0)) + self.w * (1.0 - np.abs(q @ self.quats.T))
            near = np.argpartition(d, keep - 1, axis=1)[:, :keep] if keep < n else np.broadcast_to(np.arange(n), d.shape)
            exact = pose_distance(self.positions[near], self.quats[near], p[:, None, :], q[:, None, :], self.w)
            order = np.argsort(exact, axis=1)[:, :k]
            best.append(np.take_along_axis(exact, order, axis=1))
            best_idx.append(np.take_along_axis(near, order, axis=1))
        return np.vstack(best), np.vstack(best_idx)

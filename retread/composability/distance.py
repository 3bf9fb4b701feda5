"""The paper's pose distance and an exact nearest-neighbour index for it.

d((p, q), (p', q')) = ||p - p'|| + rho,   rho = w * (1 - |q . q'|)

rho is 0 for equal quaternions and for q' = -q (the same rotation), and w for
rotations 180 degrees apart. Because d >= ||p - p'||, a KD-tree over positions
bounds the search: take position neighbours as candidates, re-rank by d, and
accept when the k-th pose distance is no larger than the farthest candidate's
position distance (anything outside the candidates is at least that far).
Rows that fail the check fall back to a ball query of that radius. Exact, and
sub-quadratic in practice.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def rho(q1: np.ndarray, q2: np.ndarray, w: float = 1.0) -> np.ndarray:
    return w * (1.0 - np.abs(np.sum(np.asarray(q1) * np.asarray(q2), axis=-1)))


def pose_distance(p1, q1, p2, q2, w: float = 1.0) -> np.ndarray:
    return np.linalg.norm(np.asarray(p1) - np.asarray(p2), axis=-1) + rho(q1, q2, w)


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
        pos_dist, idx = self.tree.query(positions, k=candidates)
        pos_dist, idx = pos_dist.reshape(len(positions), -1), idx.reshape(len(positions), -1)
        full = pos_dist + rho(self.quats[idx], quats[:, None, :], self.w)
        order = np.argsort(full, axis=1)[:, :k]
        best = np.take_along_axis(full, order, axis=1)
        best_idx = np.take_along_axis(idx, order, axis=1)
        if candidates < n:
            for row in np.flatnonzero(best[:, -1] > pos_dist[:, -1]):
                ball = np.asarray(self.tree.query_ball_point(positions[row], r=best[row, -1]), dtype=int)
                d = pose_distance(self.positions[ball], self.quats[ball], positions[row], quats[row], self.w)
                top = np.argsort(d)[:k]
                best[row], best_idx[row] = d[top], ball[top]
        return best, best_idx

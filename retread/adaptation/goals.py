"""Which sample of the downstream origin set a result method aims at.

All take start poses (positions (N, 3), quaternions (N, 4)) and return an index.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from retread.composability.distance import PoseIndex, pose_distance


def centroid_goal(pos: np.ndarray, quat: np.ndarray, w: float = 1.0) -> int:
    """RM-Centroid: the sample nearest (in position, as the paper) to the mean position."""
    return int(np.argmin(np.linalg.norm(pos - pos.mean(axis=0), axis=1)))


def density_goal(pos: np.ndarray, quat: np.ndarray, w: float = 1.0, k: int = 10) -> int:
    """RM-Density: the sample with the most neighbours within radius r (pose distance).

    r is the median distance of a sample to its k-th neighbour, so "close" adapts
    to the set's scale. Candidates come from a position ball query (pose >= position).
    """
    index = PoseIndex(pos, quat, w)
    k = min(k, len(pos) - 1)
    radius = float(np.median(index.knn(pos, quat, k + 1)[0][:, -1]))
    counts = np.zeros(len(pos), dtype=int)
    for i, ball in enumerate(index.tree.query_ball_point(pos, r=radius)):
        ball = np.asarray(ball, dtype=int)
        counts[i] = int(np.sum(pose_distance(pos[ball], quat[ball], pos[i], quat[i], w) <= radius))
    return int(np.argmax(counts))


def median_goal(pos: np.ndarray, quat: np.ndarray, w: float = 1.0, candidates: int = 256) -> int:
    """RM-Median: the medoid (the sample minimising the summed pose distance to all others).

    The medoid lies near the middle of the set, so the exact sums are computed
    only for the ``candidates`` samples nearest the coordinate-wise median
    position: O(candidates * N) instead of O(N^2).
    """
    near = cKDTree(pos).query(np.median(pos, axis=0), k=min(candidates, len(pos)))[1]
    near = np.atleast_1d(near)
    totals = [float(np.sum(pose_distance(pos, quat, pos[i], quat[i], w))) for i in near]
    return int(near[int(np.argmin(totals))])


GOALS = {"rm-centroid": centroid_goal, "rm-median": median_goal, "rm-density": density_goal}

"""The door scene as the cup scene's reach sees it: the view that lets the cup's reach serve the lever
(residual reuse, :mod:`retread.skills.residual`).

The cup's reach brings a top-down open hand to the cup's centre. Rotate the world about the lever's grasp point
so that a front grasp of the lever looks top-down, and move that point to where a typical cup stands: the hand's
pose relative to a front grasp is then the hand's pose relative to a cup, and the cup's reach steers the hand to
the lever. Its actions are rotated back. What the door has and the cup scene has not is shown as the cup scene's:
the arm's joint angles as the home posture's (a hand facing the door has no cup-scene counterpart, and the
cup's reach, shown them, stops 4-7 cm short), the target, cup, contents and cup axis as a typical cup's.

The cup's reach never learnt to turn the hand (it starts and ends top-down), so the view shows it at most
``max_turn_deg`` of the turn still to go -- inside what it was trained on -- and the residual learns the rest.
Measured with a scripted turn in place of the residual: the cup's reach through this view brought the hand to the
lever's TERM in 10/10 episodes from the door reach's origin. (Holding a hand still turning out of the door, 3 cm,
shown lower than it is, left both training seeds at 0 % after 30k steps, stopped short of the lever.)
"""

from __future__ import annotations

import numpy as np

from retread.domains.kinova3.constants import EE_DOWN_MAT, EE_DOWN_QUAT, LEVER_OUT, LEVER_RADIUS, OBSERVATION, REL_SCALE
from retread.domains.kinova3.door_options import front_grasp_orientation

_SHOWN_AS_CUP = ("joint_sin", "joint_cos", "table", "target", "object", "contents", "object_to_target", "object_up")


def observed_lever_axes(observation: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u along the lever, v across it, n out of the door) from a door observation: its object is the grasp point,
    its target the lever's pivot, its object axis v; the grasp point sits LEVER_RADIUS along u and LEVER_OUT
    along n from the pivot."""
    v = observation[OBSERVATION["object_up"]].astype(np.float64)
    d = (observation[OBSERVATION["object"]] - observation[OBSERVATION["target"]]).astype(np.float64)
    p = np.cross(v, d)  # = LEVER_OUT u - LEVER_RADIUS n, as d = LEVER_RADIUS u + LEVER_OUT n and v = n x u
    u, n = LEVER_RADIUS * d + LEVER_OUT * p, LEVER_OUT * d - LEVER_RADIUS * p
    return u / np.linalg.norm(u), v, n / np.linalg.norm(n)


def _rotation_vector(r: np.ndarray) -> np.ndarray:
    """The rotation vector of the rotation matrix ``r``."""
    import mujoco

    q, w = np.empty(4), np.empty(3)
    mujoco.mju_mat2Quat(q, r.reshape(9))
    mujoco.mju_quat2Vel(w, q, 1.0)
    return w


def _rotation_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    import mujoco

    q = np.empty(4)
    mujoco.mju_axisAngle2Quat(q, axis, angle)
    return _quat_matrix(q)


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    import mujoco

    m = np.empty(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, dtype=np.float64))
    return m.reshape(3, 3)


def _matrix_quat(m: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, m.reshape(9))
    return -q if q @ EE_DOWN_QUAT < 0 else q  # the hemisphere the simulator reports in


class CupView:
    """The door observation as a cup-scene one, and the cup's action back in the door (see the module).

    ``cup_observation``: a typical cup-scene observation at reach's origin (:func:`typical_cup_observation`),
    whose scene parts and joint angles the view shows.
    """

    def __init__(self, cup_observation, max_turn_deg: float):
        self.cup = np.asarray(cup_observation, dtype=np.float32)
        self.max_turn = np.radians(max_turn_deg)

    def front_grasp(self, observation: np.ndarray, hand: np.ndarray) -> np.ndarray:
        """The grip site's orientation in the front grasp nearer ``hand`` (approach axis, site z, into the door;
        closing axis, site x, along the lever's height; either way up), at most ``max_turn`` from ``hand``."""
        _, v, n = observed_lever_axes(observation)
        grasps = [front_grasp_orientation(s * v, n) for s in (1.0, -1.0)]
        turns = [_rotation_vector(g @ hand.T) for g in grasps]
        turn = min(turns, key=np.linalg.norm)
        angle = float(np.linalg.norm(turn))
        if angle < 1e-12:
            return hand
        return _rotation_matrix(turn / angle, min(angle, self.max_turn)) @ hand

    def __call__(self, observation: np.ndarray):
        hand = _quat_matrix(observation[OBSERVATION["ee_quat"]])
        to_cup = EE_DOWN_MAT @ self.front_grasp(observation, hand).T  # a front grasp to the cup's top-down hand
        seen = np.array(observation, dtype=np.float32, copy=True)
        for part in _SHOWN_AS_CUP:
            seen[OBSERVATION[part]] = self.cup[OBSERVATION[part]]
        cup = self.cup[OBSERVATION["object"]].astype(np.float64)
        ee = to_cup @ (observation[OBSERVATION["ee_pos"]] - observation[OBSERVATION["object"]]) + cup
        seen[OBSERVATION["ee_pos"]] = ee
        seen[OBSERVATION["ee_quat"]] = _matrix_quat(to_cup @ hand)
        seen[OBSERVATION["ee_to_object"]] = REL_SCALE * (ee - cup)

        def to_door(action: np.ndarray) -> np.ndarray:
            action = np.array(action, dtype=np.float64, copy=True)
            action[0:3] = to_cup.T @ action[0:3]  # OSC's translation and rotation, both world-frame vectors
            action[3:6] = to_cup.T @ action[3:6]
            return np.clip(action, -1.0, 1.0)

        return seen, to_door


def typical_cup_observation(cup_domain, option: str = "reach", episodes: int = 20, seed: int = 0) -> np.ndarray:
    """The mean observation at ``option``'s origin in the cup scene, over ``episodes`` resets."""
    env = cup_domain.make_env(option)
    try:
        return np.mean([env.reset(seed=seed + i)[0] for i in range(episodes)], axis=0)
    finally:
        env.close()

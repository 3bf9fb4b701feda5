"""The robosuite door scene: robosuite's latched door on the cup scene's table, in front of the same arm.

Robosuite's ``Door`` task puts its ``DoorObject`` on a small table with the
arm at the table's base offset; this scene puts the same fixture (latched,
hinge friction 0 and damping 0.1, as ``Door(use_latch=True)`` builds it) on the
cup scene's table, so the arm, its base, its home pose, the controller and the
table are the cup scene's (:class:`~.scene.Kinova3TableEnv`). Robosuite
randomises the door by +-1 cm and 0.25 rad of yaw; here the pose is drawn
from :attr:`rng` over :data:`~.constants.DOOR_X`, ``DOOR_Y``, ``DOOR_YAW`` and
written into the model (``body_pos``/``body_quat`` of the door's root body)
at every reset.
"""

from __future__ import annotations

import numpy as np

from retread.domains.kinova3 import _quiet  # noqa: F401  (before robosuite)
from retread.domains.kinova3.constants import DOOR_DAMPING, DOOR_FRICTION, DOOR_X, DOOR_Y, DOOR_YAW, TABLE_OFFSET
from retread.domains.kinova3.scene import Kinova3TableEnv
from robosuite.models.objects import DoorObject, MujocoObject


def yaw_quat(yaw: float) -> np.ndarray:
    """(w, x, y, z) of a rotation by ``yaw`` about world z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def sample_door_pose(rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """The door's root body position and yaw: uniform over the placement ranges, the frame standing on the table."""
    x, y = rng.uniform(*DOOR_X), rng.uniform(*DOOR_Y)
    return np.array([TABLE_OFFSET[0] + x, TABLE_OFFSET[1] + y, TABLE_OFFSET[2] + DOOR_HALF_HEIGHT]), float(rng.uniform(*DOOR_YAW))


#: the door's root body sits this far above its bottom (robosuite's ``bottom_site``)
DOOR_HALF_HEIGHT = 0.3


class Kinova3DoorEnv(Kinova3TableEnv):
    """The table scene with robosuite's latched door (``DoorObject(lock=True)``)."""

    def __init__(self, *args, **kwargs):
        self.door = None
        super().__init__(*args, **kwargs)

    def _load_objects(self) -> list[MujocoObject]:
        self.door = DoorObject(name="Door", friction=DOOR_FRICTION, damping=DOOR_DAMPING, lock=True)
        return [self.door]

    def _setup_references(self):
        super()._setup_references()
        model = self.sim.model
        self.door_root_id = model.body_name2id(self.door.root_body)
        self.door_body_id = model.body_name2id(self.door.door_body)
        self.latch_body_id = model.body_name2id(self.door.latch_body)
        self.handle_site_id = model.site_name2id(self.door.important_sites["handle"])
        self.hinge_qpos_addr = model.get_joint_qpos_addr(self.door.joints[0])
        self.latch_qpos_addr = model.get_joint_qpos_addr(self.door.joints[1])

    def set_door_pose(self, pos, quat) -> None:
        """Where the door stands: the root body's pose in the model (a reset writes it, a state restores it)."""
        self.sim.model.body_pos[self.door_root_id] = np.asarray(pos, dtype=np.float64)
        self.sim.model.body_quat[self.door_root_id] = np.asarray(quat, dtype=np.float64)

    def _reset_internal(self):
        super()._reset_internal()
        if self.deterministic_reset:
            return
        pos, yaw = sample_door_pose(self.rng)
        self.set_door_pose(pos, yaw_quat(yaw))

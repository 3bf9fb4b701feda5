"""The Kinova3 door scene as a :class:`~retread.domains.base.Simulator`.

Everything but the door is :class:`~.simulator.Kinova3Base`: the arm, the
controller, the state, IK, the contact analysis. The fingers may hold the
lever (the ``handle`` geom); any other contact of the arm or gripper -- panel,
frame, the lever's pivot, the table -- is a collision.

Observation: the cup scene's layout with the lever's grasp point in the cup's
place, the lever's pivot in the target's, and the hinge angle in the cup
contents' (0 for a shut door, as the cup's "none"), so a policy of the cup
scene runs here unchanged and its object-relative inputs mean the same: grip
site to the object it grasps, the object to the point it is steered about;
the lever's up-axis in the cup's.

State: the cup scene's, with the door's pose in the model (root body
``body_pos``/``body_quat``, written at every reset) in place of the cup
contents and target.
"""

from __future__ import annotations

import numpy as np

from retread.domains.kinova3.door_options import LAYOUT
from retread.domains.kinova3.door_scene import Kinova3DoorEnv
from retread.domains.kinova3.simulator import Kinova3Base


class Kinova3DoorSimulator(Kinova3Base):
    """Kinova Gen3 + Robotiq 85 in front of robosuite's latched door (see :class:`Kinova3Base` for the actions)."""

    env_class = Kinova3DoorEnv
    layout = LAYOUT
    scene_state_size = 7  # the door's root body position and quaternion

    def _setup_scene(self) -> None:
        env = self.env
        self.door_root = int(env.door_root_id)
        self.door_body = int(env.door_body_id)
        self.latch_body = int(env.latch_body_id)
        self.handle_site = int(env.handle_site_id)
        self.hinge_qpos, self.latch_qpos = int(env.hinge_qpos_addr), int(env.latch_qpos_addr)
        joints = [self.m.jnt_qposadr.tolist().index(a) for a in (self.hinge_qpos, self.latch_qpos)]
        self.hinge_qvel, self.latch_qvel = (int(self.m.jnt_dofadr[j]) for j in joints)
        self.object_geoms = np.array([self.geom_id(env.door.naming_prefix + "handle")], dtype=np.intp)

    def _scene_features(self, ee_pos, ee_quat, opening, grasped, table):
        d = self.d
        handle = d.site_xpos[self.handle_site].copy()
        pivot = d.xpos[self.latch_body]
        hinge = float(d.qpos[self.hinge_qpos])
        # the panel's local -y is its outward side; less the hinge angle, the closed door's normal
        outward = -d.xmat[self.door_body].reshape(3, 3)[:, 1]
        normal_yaw = np.angle(np.exp(1j * (np.arctan2(outward[1], outward[0]) - hinge)))
        features = np.empty(LAYOUT.size)
        features[0:3] = ee_pos
        features[3:7] = ee_quat
        features[7] = opening
        features[8:11] = handle
        features[11] = normal_yaw
        features[12] = hinge
        features[13] = d.qpos[self.latch_qpos]
        features[14] = 1.0 if grasped else 0.0
        features[15] = table[2]
        return features, [], (pivot, handle, hinge, d.xmat[self.latch_body].reshape(3, 3)[:, 2])

    def _scene_state(self) -> np.ndarray:
        return np.concatenate([self.m.body_pos[self.door_root], self.m.body_quat[self.door_root]])

    def _set_scene_state(self, values: np.ndarray) -> None:
        self.env.set_door_pose(values[:3], values[3:7])

    # --- teleport primitives for the stagers -------------------------------------

    def set_door_joints(self, hinge: float, latch: float) -> None:
        self.d.qpos[self.hinge_qpos], self.d.qpos[self.latch_qpos] = hinge, latch
        self.d.qvel[[self.hinge_qvel, self.latch_qvel]] = 0.0

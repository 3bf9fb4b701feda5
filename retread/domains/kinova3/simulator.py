"""The Kinova3 scenes as :class:`~retread.domains.base.Simulator` s: the shared arm, and the cup scene.

:class:`Kinova3Base` is what every Kinova3 scene shares: one robosuite env
(a :class:`~.scene.Kinova3TableEnv`) per simulator, read directly from MuJoCo
data for observations, features and constraint checks (robosuite's
observables are off); the *complete* state -- MuJoCo integration state, the
scene's model-side settings, and the robosuite controller state that
``sim.get_state()`` misses (robosuite issue #417) -- saved and restored; the
observation layout; the contact analysis (grasp, collision); IK and the
teleport primitives the stagers use (:meth:`~Kinova3Base.solve_ik`,
:meth:`~Kinova3Base.finish_staging`, ...). :class:`Kinova3Simulator` is the
cup scene; :mod:`.door_simulator` the door scene.

Derived data (positions, contacts) is recomputed after every step
(``mj_kinematics`` + ``mj_collision``: robosuite's last substep computed them
before it integrated) and every restore (``mj_forward``), so features are a
function of the saved state alone: restoring a state gives back exactly the
features recorded with it. Neither touches the integration state, so the
trajectory does not change; the rest of ``mj_forward`` (velocities, actuation,
the constraint solve) is left to the next step, which recomputes it.
"""

from __future__ import annotations

import zlib

import gymnasium as gym
import mujoco
import numpy as np

from retread.domains.base import Simulator
from retread.domains.kinova3 import _quiet  # noqa: F401  (before robosuite)
from retread.domains.kinova3.constants import (
    CUP_CONTENTS,
    EE_DOWN_QUAT,
    FINGER_CLOSED_Q,
    FINGER_OPEN_Q,
    OFF_TABLE_MARGIN,
    REL_SCALE,
    TABLE_HALF_X,
    TABLE_HALF_Y,
    TIPPED_DEG,
)
from retread.domains.kinova3.options import LAYOUT, cup_axis_cos
from retread.domains.kinova3.scene import Kinova3CupEnv

_STATE_MAGIC = 31337.0  # first entry of every state vector: "this is a Kinova3 simulator state"
_STATE_VERSION = 1.0
_HEADER = ("magic", "version", "nq", "nv", "na", "nu", "nmocap", "model_crc", "payload")
_MJ_STATE = mujoco.mjtState.mjSTATE_INTEGRATION  # time, qpos, qvel, act, warmstart, ctrl, applied forces, mocap, ...

# geom categories for the collision check
_OTHER, _ARM, _GRIPPER, _OBJECT, _TABLE = 0, 1, 2, 3, 4  # _OBJECT: what the fingers may hold

_BLAS_LIMITED = False


def limit_blas_threads() -> None:
    """One BLAS thread for this process (threadpoolctl; process-wide, so opt-in).

    The OSC controller solves 7x7 systems every 2 ms substep. Measured on the
    2-core dev machine this made no difference beyond noise (those matrices
    stay below OpenBLAS's threading threshold; see
    ``benchmarks/kinova3_env_speed.py``); it is offered for machines where
    many env processes oversubscribe the cores.
    """
    global _BLAS_LIMITED
    if _BLAS_LIMITED:
        return
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl ships with scikit-learn/SB3 stacks
        return
    threadpool_limits(limits=1, user_api="blas")
    _BLAS_LIMITED = True


def _canonical(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return -q if float(np.dot(q, ref)) < 0.0 else q


class Kinova3Base(Simulator):
    """Kinova Gen3 + Robotiq 85, OSC_POSE at 20 Hz, over a table; a subclass adds the scene's objects.

    Actions: 7-D in [-1, 1] -- OSC delta position (x, y, z; 5 cm per step at
    1.0), delta orientation (axis-angle; 0.1 rad per step at 1.0), and the
    gripper (> 0 closes, < 0 opens, by 0.2 of its range per step).

    Observation (the same layout in every scene, so one policy runs in any of them): arm joint sin/cos,
    joint vel, ee pos, ee quat (wxyz), finger qpos, finger qvel, table top xyz, the scene's *target*,
    *object* and *contents* (cup scene: target marker, cup, what the cup holds -- paper V.A), then, as robosuite's
    own tasks do (gripper_to_cube_pos), the relative vectors every option steers by: grip site to object,
    object to target, in decimetres (REL_SCALE) so they span about the same range as the rest; last the object's
    up-axis in the world frame, so a policy can see a cup tilted in the hand (appended after the rest: the
    policies trained before it run on the leading part, :mod:`retread.skills.observation`).

    A subclass provides :attr:`env_class`, :meth:`_setup_scene` (its bodies and the geoms the fingers may
    hold, :attr:`object_geoms`), :meth:`_scene_features` and the model-side settings of its state.
    """

    env_class: type
    #: how many values the scene's model-side settings add to the state (after the MuJoCo state)
    scene_state_size: int

    def __init__(self, seed: int | None = None, *, limit_threads: bool = False, **env_kwargs):
        if limit_threads:
            limit_blas_threads()
        self.env = self.env_class(seed=seed, **env_kwargs)
        self._setup()
        self._dirty = True
        self._cache: dict[str, np.ndarray] = {}
        self._held_grasp = None  # calibrated lazily by the object-in-hand stagers
        self.env.reset()
        self._after_change()

    # --- setup ----------------------------------------------------------------

    def _setup(self) -> None:
        env = self.env
        self.m = m = env.sim.model._model
        self.d = env.sim.data._data
        robot = env.robots[0]
        self.robot = robot
        self.gripper_model = robot.gripper["right"]
        self.arm_qpos = np.array(robot._ref_joint_pos_indexes, dtype=np.intp)
        self.arm_qvel = np.array(robot._ref_joint_vel_indexes, dtype=np.intp)
        self.grip_qpos = np.array(robot._ref_gripper_joint_pos_indexes["right"], dtype=np.intp)
        self.grip_qvel = np.array(robot._ref_gripper_joint_vel_indexes["right"], dtype=np.intp)
        # finger_joint and right_outer_knuckle_joint: the two actuated knuckles
        self.knuckle_qpos = self.grip_qpos[[0, 3]]
        self.site_id = int(robot.eef_site_id["right"])
        self.table_site = int(env.table_top_id)
        self.arm_joint_ids = np.array([m.jnt_qposadr.tolist().index(a) for a in self.arm_qpos])
        self.arm_limited = m.jnt_limited[self.arm_joint_ids].astype(bool)
        self.arm_range = m.jnt_range[self.arm_joint_ids].copy()
        self.arm_home = np.array(robot.init_qpos, dtype=np.float64)

        cat = np.zeros(m.ngeom, dtype=np.int8)
        arm_bodies = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in robot.robot_model.bodies}
        grip_bodies = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in self.gripper_model.bodies}
        for g in range(m.ngeom):
            body = int(m.geom_bodyid[g])
            if body in grip_bodies:
                cat[g] = _GRIPPER
            elif body in arm_bodies:
                cat[g] = _ARM
        self._setup_scene()
        cat[self.object_geoms] = _OBJECT
        cat[self.geom_id("table_collision")] = _TABLE
        self.geom_cat = cat
        pads = self.gripper_model.important_geoms
        self.left_pad = np.zeros(m.ngeom, dtype=bool)
        self.left_pad[[self.geom_id(n) for n in pads["left_fingerpad"]]] = True
        self.right_pad = np.zeros(m.ngeom, dtype=bool)
        self.right_pad[[self.geom_id(n) for n in pads["right_fingerpad"]]] = True
        self.is_object = np.zeros(m.ngeom, dtype=bool)
        self.is_object[self.object_geoms] = True

        self._mj_state_size = mujoco.mj_stateSize(m, _MJ_STATE)
        self._model_crc = float(
            zlib.crc32(bytes(m.names) + np.array([m.nq, m.nv, m.na, m.nu, m.nbody, m.ngeom, m.njnt]).tobytes())
        )
        self._payload = self._mj_state_size + self.scene_state_size + 3 + 9 + 7 + 6 + 6 + 1 + 2 + 2 + 1
        self._dims = np.array([m.nq, m.nv, m.na, m.nu, m.nmocap], dtype=np.float64)

        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(7,), dtype=np.float32)
        self._action_low = self.action_space.low.astype(np.float64)
        self._action_high = self.action_space.high.astype(np.float64)
        bounds = [(14, 1.0), (7, 50.0), (3, 5.0), (4, 1.0), (6, np.pi), (6, 100.0), (9, 5.0), (1, 1.0), (6, 30.0),
                  (3, 1.0)]
        high = np.concatenate([np.full(n, b) for n, b in bounds]).astype(np.float32)
        self.observation_space = gym.spaces.Box(-high, high, dtype=np.float32)
        self._obs_high = high

    def geom_id(self, name: str) -> int:
        return mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_GEOM, name)

    def _setup_scene(self) -> None:
        """The scene's references; must set :attr:`object_geoms`, the geoms the fingers may touch and hold."""
        raise NotImplementedError

    @property
    def arm_controller(self):
        # robosuite rebuilds controllers on every reset: never cache these objects
        return self.robot.composite_controller.part_controllers["right"]

    @property
    def gripper_controller(self):
        return self.robot.composite_controller.part_controllers["right_gripper"]

    # --- Simulator API ---------------------------------------------------------

    def new_scene(self, rng: np.random.Generator) -> None:
        """Robosuite reset with placements, initial-joint noise and the cup's contents all drawn from ``rng``."""
        self.env.rng = rng
        self.env.reset()
        self._after_change()

    def step(self, action: np.ndarray) -> None:
        action = np.clip(np.asarray(action, dtype=np.float64).reshape(7), self._action_low, self._action_high)
        self.env.step(action)
        self._after_change()

    def observation(self) -> np.ndarray:
        self._refresh()
        return self._cache["obs"].copy()

    def features(self) -> np.ndarray:
        self._refresh()
        return self._cache["features"].copy()

    def violations(self) -> tuple[str, ...]:
        self._refresh()
        return self._cache["violations"]

    def close(self) -> None:
        self.env.close()

    # --- derived data ----------------------------------------------------------

    def _after_change(self) -> None:
        mujoco.mj_kinematics(self.m, self.d)
        mujoco.mj_collision(self.m, self.d)
        self._dirty = True

    def _refresh(self) -> None:
        if not self._dirty:
            return
        d = self.d
        ee_pos = d.site_xpos[self.site_id].copy()
        ee_quat = np.empty(4)
        mujoco.mju_mat2Quat(ee_quat, d.site_xmat[self.site_id])
        ee_quat = _canonical(ee_quat, EE_DOWN_QUAT)
        knuckle = float(np.mean(d.qpos[self.knuckle_qpos]))
        opening = min(max((FINGER_CLOSED_Q - knuckle) / (FINGER_CLOSED_Q - FINGER_OPEN_Q), 0.0), 1.0)
        table = d.site_xpos[self.table_site]

        ncon = d.ncon
        grasped = False
        collision = False
        if ncon:
            pairs = d.contact.geom[:ncon]
            g1, g2 = pairs[:, 0], pairs[:, 1]
            obj1, obj2 = self.is_object[g1], self.is_object[g2]
            left = (self.left_pad[g1] & obj2) | (self.left_pad[g2] & obj1)
            right = (self.right_pad[g1] & obj2) | (self.right_pad[g2] & obj1)
            grasped = bool(left.any() and right.any())
            c1, c2 = self.geom_cat[g1], self.geom_cat[g2]
            robot1 = (c1 == _ARM) | (c1 == _GRIPPER)
            robot2 = (c2 == _ARM) | (c2 == _GRIPPER)
            allowed = ((c1 == _GRIPPER) & (c2 == _GRIPPER)) | ((c1 == _GRIPPER) & (c2 == _OBJECT)) | (
                (c1 == _OBJECT) & (c2 == _GRIPPER)
            )
            collision = bool(((robot1 | robot2) & ~allowed).any())

        features, violations, (target, obj, contents, obj_up) = self._scene_features(ee_pos, ee_quat, opening, grasped,
                                                                                      table)
        if collision:
            violations = ["collision", *violations]
        q = d.qpos[self.arm_qpos]
        obs = np.concatenate(
            [
                np.sin(q),
                np.cos(q),
                d.qvel[self.arm_qvel],
                ee_pos,
                ee_quat,
                d.qpos[self.grip_qpos],
                d.qvel[self.grip_qvel],
                table,
                target,
                obj,
                (contents,),
                REL_SCALE * (ee_pos - obj),
                REL_SCALE * (obj - target),
                obj_up,
            ]
        ).astype(np.float32)
        np.clip(obs, -self._obs_high, self._obs_high, out=obs)  # only bites if the physics blew up
        self._cache = {"features": features, "violations": tuple(violations), "obs": obs}
        self._dirty = False

    def _scene_features(self, ee_pos, ee_quat, opening, grasped, table) -> tuple[np.ndarray, list[str], tuple]:
        """(features in :attr:`layout`, the scene's own violations, (target, object, contents, the object's up-axis)
        for the observation)."""
        raise NotImplementedError

    def contacts(self) -> list[tuple[str, str, float]]:
        """Current contacts as (geom, geom, distance) -- for debugging and tests."""
        m, d = self.m, self.d
        name = lambda g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g))  # noqa: E731
        pairs, dists = d.contact.geom[: d.ncon], d.contact.dist[: d.ncon]
        return [(name(a), name(b), float(dist)) for (a, b), dist in zip(pairs, dists)]

    def object_penetration(self) -> float:
        """Deepest penetration (>= 0) between the held object and anything but the table; 0 if none."""
        d = self.d
        if not d.ncon:
            return 0.0
        pairs = d.contact.geom[: d.ncon]
        dist = d.contact.dist[: d.ncon]
        cat1, cat2 = self.geom_cat[pairs[:, 0]], self.geom_cat[pairs[:, 1]]
        with_obj = ((cat1 == _OBJECT) & (cat2 != _TABLE)) | ((cat2 == _OBJECT) & (cat1 != _TABLE))
        return float(max(0.0, -dist[with_obj].min())) if with_obj.any() else 0.0

    # --- state -------------------------------------------------------------------

    def get_state(self) -> np.ndarray:
        m, d = self.m, self.d
        osc = self.arm_controller
        grip = self.gripper_controller
        mj = np.empty(self._mj_state_size)
        mujoco.mj_getState(m, d, mj, _MJ_STATE)
        current_action = np.broadcast_to(np.asarray(self.gripper_model.current_action, dtype=np.float64), (2,))
        goal_qvel = grip.goal_qvel
        goal_qvel = (
            np.asarray(goal_qvel, dtype=np.float64)
            if goal_qvel is not None and np.size(goal_qvel) == 2
            else current_action
        )
        header = np.concatenate([[_STATE_MAGIC, _STATE_VERSION], self._dims, [self._model_crc, self._payload]])
        payload = np.concatenate(
            [
                mj,
                self._scene_state(),
                np.asarray(osc.goal_pos, dtype=np.float64).reshape(3),
                np.asarray(osc.goal_ori, dtype=np.float64).reshape(9),
                np.asarray(osc.initial_joint, dtype=np.float64).reshape(7),
                np.asarray(osc.kp, dtype=np.float64).reshape(6),
                np.asarray(osc.kd, dtype=np.float64).reshape(6),
                [1.0 if osc._goal_update_mode == "desired" else 0.0],
                current_action,
                goal_qvel.reshape(2),
                [float(self.env.timestep)],
            ]
        )
        assert payload.size == self._payload
        return np.concatenate([header, payload])

    def check_state(self, state) -> np.ndarray:
        """Validate a state vector's header against this model; return it as float64."""
        state = np.asarray(state, dtype=np.float64)
        n = len(_HEADER)
        if state.ndim != 1 or state.size < n or state[0] != _STATE_MAGIC:
            raise ValueError(
                "not a Kinova3 simulator state (expected a flat vector from Kinova3Simulator.get_state(), "
                f"got shape {state.shape})"
            )
        if state[1] != _STATE_VERSION:
            raise ValueError(f"Kinova3 state has format version {state[1]:g}, this simulator reads {_STATE_VERSION:g}")
        dims = state[2:7]
        if not np.array_equal(dims, self._dims) or state[7] != self._model_crc:
            theirs = dict(zip(("nq", "nv", "na", "nu", "nmocap"), dims.astype(int).tolist()))
            ours = dict(zip(("nq", "nv", "na", "nu", "nmocap"), self._dims.astype(int).tolist()))
            raise ValueError(
                f"state is from a different MuJoCo model ({theirs}, signature {int(state[7])}) than this "
                f"simulator ({ours}, signature {int(self._model_crc)}); it cannot be restored here"
            )
        if state[8] != self._payload or state.size != n + self._payload:
            raise ValueError(
                f"Kinova3 state has {state.size - n} payload values, expected {self._payload} (truncated or corrupt)"
            )
        return state

    def _scene_state(self) -> np.ndarray:
        """The scene's model-side settings (``scene_state_size`` values): what ``mj_getState`` does not save."""
        raise NotImplementedError

    def _set_scene_state(self, values: np.ndarray) -> None:
        raise NotImplementedError

    def at_rest(self, state: np.ndarray) -> np.ndarray:
        state = self.check_state(state).copy()
        qvel = len(_HEADER) + 1 + self.m.nq  # the MuJoCo state starts with time, then qpos, then qvel
        state[qvel : qvel + self.m.nv] = 0.0
        return state

    def set_state(self, state: np.ndarray) -> None:
        state = self.check_state(state)
        p = state[len(_HEADER) :]
        i = self._mj_state_size
        self._set_scene_state(p[i : i + self.scene_state_size])
        i += self.scene_state_size
        mujoco.mj_setState(self.m, self.d, p[: self._mj_state_size], _MJ_STATE)
        osc = self.arm_controller
        osc.goal_pos = p[i : i + 3].copy()
        osc.goal_ori = p[i + 3 : i + 12].reshape(3, 3).copy()
        osc.initial_joint = p[i + 12 : i + 19].copy()
        osc.kp = p[i + 19 : i + 25].copy()
        osc.kd = p[i + 25 : i + 31].copy()
        osc._goal_update_mode = "desired" if p[i + 31] > 0.5 else "achieved"
        i += 32
        self.gripper_model.current_action = p[i : i + 2].copy()
        grip = self.gripper_controller
        grip.goal_qvel = p[i + 2 : i + 4].copy()
        self.env.timestep = int(p[i + 4])
        self.env.cur_time = float(self.d.time)
        mujoco.mj_forward(self.m, self.d)
        osc.new_update = True
        grip.new_update = True
        self._dirty = True

    # --- teleport primitives for the stagers -------------------------------------

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.d.site_xpos[self.site_id].copy(), self.d.site_xmat[self.site_id].reshape(3, 3).copy()

    def solve_ik(
        self,
        pos,
        mat,
        q_seed=None,
        *,
        iters: int = 60,
        damping: float = 0.05,
        tol_pos: float = 2e-4,
        tol_rot: float = 2e-3,
        null_gain: float = 0.05,
    ) -> tuple[np.ndarray, bool]:
        """Damped-least-squares IK of the grip site on the arm joints (kinematics only, no stepping).

        Leaves the arm at the solution (velocities untouched); call :meth:`finish_staging` after.
        Returns (joint angles, converged).
        """
        m, d = self.m, self.d
        pos = np.asarray(pos, dtype=np.float64)
        target_quat = np.empty(4)
        mujoco.mju_mat2Quat(target_quat, np.asarray(mat, dtype=np.float64).reshape(9))
        q = (self.arm_home if q_seed is None else np.asarray(q_seed, dtype=np.float64)).copy()
        jacp = np.zeros((3, m.nv))
        jacr = np.zeros((3, m.nv))
        cur_quat, neg, dq_quat, err = np.empty(4), np.empty(4), np.empty(4), np.empty(6)
        eye6 = np.eye(6)
        eye7 = np.eye(len(q))
        lo, hi = self.arm_range[:, 0], self.arm_range[:, 1]
        converged = False
        for _ in range(iters):
            d.qpos[self.arm_qpos] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            err[:3] = pos - d.site_xpos[self.site_id]
            mujoco.mju_mat2Quat(cur_quat, d.site_xmat[self.site_id])
            mujoco.mju_negQuat(neg, cur_quat)
            mujoco.mju_mulQuat(dq_quat, target_quat, neg)
            mujoco.mju_quat2Vel(err[3:], dq_quat, 1.0)
            if np.linalg.norm(err[:3]) < tol_pos and np.linalg.norm(err[3:]) < tol_rot:
                converged = True
                break
            mujoco.mj_jacSite(m, d, jacp, jacr, self.site_id)
            J = np.vstack([jacp[:, self.arm_qvel], jacr[:, self.arm_qvel]])
            # damping fades out near the goal so the solution converges to the tolerance
            lam = damping * min(1.0, float(np.linalg.norm(err)) / 0.05)
            dq = J.T @ np.linalg.solve(J @ J.T + (lam**2) * eye6, err)
            # pull toward the home posture in the exact null space (keeps the elbow where robosuite has it)
            J_pinv = np.linalg.pinv(J, rcond=1e-4)
            dq += null_gain * (eye7 - J_pinv @ J) @ (self.arm_home - q)
            step = np.abs(dq).max()
            if step > 0.3:
                dq *= 0.3 / step
            q = q + dq
            q = np.where(self.arm_limited, np.clip(q, lo, hi), q)
        d.qpos[self.arm_qpos] = q
        return q, converged

    def set_gripper(self, qpos, command: float) -> None:
        """Finger joint angles (6) and the gripper command state (-1 open ... 1 closed)."""
        self.d.qpos[self.grip_qpos] = qpos
        self.d.qvel[self.grip_qvel] = 0.0
        self.gripper_model.current_action = np.full(2, float(command))

    def open_gripper(self) -> None:
        self.set_gripper(self.gripper_model.init_qpos, -1.0)

    def finish_staging(self) -> None:
        """After teleporting: zero velocities and warm start, recompute, re-sync controller goals to the pose."""
        d = self.d
        d.qvel[:] = 0.0
        d.qacc_warmstart[:] = 0.0
        d.act[:] = 0.0
        mujoco.mj_forward(self.m, d)
        cc = self.robot.composite_controller
        cc.update_state()
        for controller in cc.part_controllers.values():
            controller.update(force=True)
        cc.reset()  # goal = current pose (OSC) / current command (gripper): no jump on the first step
        self.gripper_controller.goal_qvel = np.asarray(self.gripper_model.current_action, dtype=np.float64).copy()
        self._after_change()

    def settle(self, steps: int, gripper: float) -> None:
        """Hold the arm where it is for a few control steps with the gripper command ``gripper``."""
        action = np.zeros(7)
        action[6] = gripper
        for _ in range(steps):
            self.env.step(action)
        self._after_change()


class Kinova3Simulator(Kinova3Base):
    """The cup scene: a cup and a target marker on the table (paper V.A)."""

    env_class = Kinova3CupEnv
    layout = LAYOUT
    scene_state_size = 4  # cup contents, target marker position

    def _setup_scene(self) -> None:
        env = self.env
        self.cup_body = int(env.cup_body_id)
        self.target_body = int(env.target_body_id)
        self.cup_qpos = np.arange(env.cup_qpos_addr[0], env.cup_qpos_addr[1])
        self.cup_qvel = np.arange(env.cup_qvel_addr[0], env.cup_qvel_addr[1])
        self.object_geoms = np.array([self.geom_id(n) for n in env.cup.contact_geoms], dtype=np.intp)
        self._tipped_cos = {c: float(np.cos(np.radians(TIPPED_DEG[c]))) for c in CUP_CONTENTS}

    @property
    def contents(self) -> int:
        return int(self.env.contents)

    def _scene_features(self, ee_pos, ee_quat, opening, grasped, table):
        d = self.d
        cup_pos = d.xpos[self.cup_body].copy()
        cup_quat = d.xquat[self.cup_body].copy()
        if cup_quat[0] < 0:
            cup_quat = -cup_quat
        target = d.xpos[self.target_body]
        contents = float(self.env.contents)
        features = np.empty(LAYOUT.size)
        features[0:3] = ee_pos
        features[3:7] = ee_quat
        features[7] = opening
        features[8:11] = cup_pos
        features[11:15] = cup_quat
        features[15:18] = target
        features[18] = contents
        features[19] = 1.0 if grasped else 0.0
        features[20] = table[2]

        violations = []
        if cup_axis_cos(LAYOUT.view(features)) < self._tipped_cos[int(contents)]:
            violations.append("cup_tipped")
        dx = abs(cup_pos[0] - table[0]) - TABLE_HALF_X
        dy = abs(cup_pos[1] - table[1]) - TABLE_HALF_Y
        if dx > OFF_TABLE_MARGIN or dy > OFF_TABLE_MARGIN or cup_pos[2] < table[2]:
            violations.append("cup_off_table")
        return features, violations, (target, cup_pos, contents, d.xmat[self.cup_body].reshape(3, 3)[:, 2])

    def robosuite_grasp(self) -> bool:
        """Robosuite's own grasp check (slower; :meth:`features` computes the same from the contact arrays)."""
        return bool(self.env._check_grasp(gripper=self.gripper_model, object_geoms=self.env.cup))

    def _scene_state(self) -> np.ndarray:
        return np.concatenate([[float(self.env.contents)], self.m.body_pos[self.target_body]])

    def _set_scene_state(self, values: np.ndarray) -> None:
        contents = int(values[0])
        if contents not in CUP_CONTENTS:
            raise ValueError(f"Kinova3 state has cup contents {values[0]!r}, expected one of {CUP_CONTENTS}")
        self.env.set_contents(contents)
        self.env.set_target(values[1:4])

    def set_cup_pose(self, pos, quat) -> None:
        self.d.qpos[self.cup_qpos[:3]] = np.asarray(pos, dtype=np.float64)
        self.d.qpos[self.cup_qpos[3:]] = np.asarray(quat, dtype=np.float64)
        self.d.qvel[self.cup_qvel] = 0.0

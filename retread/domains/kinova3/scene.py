"""The robosuite scenes: a table and a Kinova Gen3 arm, with a green cup and a target marker or a door.

:class:`Kinova3TableEnv` is what every Kinova3 scene shares: the table, the
arm at the same base and home pose, the OSC_POSE controller at 20 Hz, cached
action limits, no robosuite observables, rewards or done. A scene adds its
objects: :class:`Kinova3CupEnv` a cup and a target marker (paper section V.A,
placed through a robosuite placement sampler), :class:`.door_scene.Kinova3DoorEnv`
robosuite's latched door. The envs know nothing about options; the simulators wrap them.

It imports :mod:`._quiet` first, which silences robosuite's logger before
robosuite is first imported.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from retread.domains.kinova3 import _quiet  # noqa: F401  (before robosuite)
from retread.domains.kinova3.constants import (
    CUP_CONTENTS,
    CONTROL_FREQ,
    CUP_HALF_HEIGHT,
    CUP_MASS,
    CUP_RADIUS,
    MIN_SEPARATION,
    OSC_MAX_ROTATION,
    OSC_MAX_TRANSLATION,
    PLACEMENT_X,
    PLACEMENT_Y,
    TABLE_FULL_SIZE,
    TABLE_OFFSET,
    TARGET_HALF_HEIGHT,
    TARGET_RADIUS,
)
from robosuite.controllers import load_composite_controller_config
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import TableArena
from robosuite.models.objects import CylinderObject, MujocoObject
from robosuite.models.tasks import ManipulationTask
from robosuite.robots import ROBOT_CLASS_MAPPING
from robosuite.robots.fixed_base_robot import FixedBaseRobot
from robosuite.utils import RandomizationError
from robosuite.utils.placement_samplers import UniformRandomSampler

TABLE_FRICTION = (1.0, 5e-3, 1e-4)
CUP_RGBA = (0.1, 0.75, 0.2, 1.0)
TARGET_RGBA = (0.1, 0.9, 0.2, 0.5)




def kinova3_osc_config() -> dict:
    """Kinova3's default composite controller config with the arm part set to OSC_POSE."""
    config = load_composite_controller_config(robot="Kinova3")
    arm = config["body_parts"]["right"]
    arm["type"] = "OSC_POSE"
    arm["input_type"] = "delta"
    arm["output_max"] = [OSC_MAX_TRANSLATION] * 3 + [OSC_MAX_ROTATION] * 3
    arm["output_min"] = [-OSC_MAX_TRANSLATION] * 3 + [-OSC_MAX_ROTATION] * 3
    arm.setdefault("gripper", {"type": "GRIP"})
    return config


class SeparatedUniformSampler(UniformRandomSampler):
    """Uniform placement on the table with a minimum centre-to-centre distance between all objects."""

    def __init__(self, *args, min_separation: float = MIN_SEPARATION, max_tries: int = 1000, **kwargs):
        super().__init__(*args, **kwargs)
        self.min_separation = float(min_separation)
        self.max_tries = int(max_tries)

    def sample(self, fixtures=None, reference=None, on_top=True):
        for _ in range(self.max_tries):
            placed = super().sample(fixtures=fixtures, reference=reference, on_top=on_top)
            xy = np.array([pos[:2] for pos, _, _ in placed.values()])
            gaps = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=-1)
            if np.all(gaps[np.triu_indices(len(xy), 1)] >= self.min_separation):
                return placed
        raise RandomizationError(f"could not place objects {self.min_separation} m apart")


class CachedLimitsRobot(FixedBaseRobot):
    """Robosuite's ``FixedBaseRobot`` with its action limits cached per controller load.

    Robosuite recomputes ``action_limits`` (array concatenations over all controller
    parts) three times per 2 ms physics substep -- ``action_dim`` in two places of
    ``_pre_action`` and one assert in ``control`` -- ~75 times per control step,
    about 8 % of a step. The limits only change when the controllers are rebuilt.
    """

    _cached_limits = None

    def _load_controller(self):
        super()._load_controller()
        self._cached_limits = None

    @property
    def action_limits(self):
        if self._cached_limits is None:
            self._cached_limits = super().action_limits
        return self._cached_limits

    @property
    def action_dim(self):
        return self.action_limits[0].shape[0]


class Kinova3TableEnv(ManipulationEnv):
    """Table + Kinova3 (Robotiq 85 gripper, OSC_POSE at 20 Hz); a subclass adds its objects (:meth:`_load_objects`).

    Robosuite's observables are not created unless ``observables=True`` (they
    are updated at every 2 ms substep; the simulators read MuJoCo data directly
    once per step instead), and the robot's action limits are cached
    (:class:`CachedLimitsRobot`) unless ``cache_action_limits=False``.
    """

    def __init__(
        self,
        robots="Kinova3",
        controller_configs=None,
        initialization_noise="default",
        observables: bool = False,
        cache_action_limits: bool = True,
        seed=None,
        **kwargs,
    ):
        self.table_full_size = TABLE_FULL_SIZE
        self.table_offset = np.array(TABLE_OFFSET, dtype=np.float64)
        self.use_observables = observables
        self.cache_action_limits = cache_action_limits
        self.placement_initializer = None
        defaults = dict(
            env_configuration="default",
            base_types="default",
            gripper_types="default",
            use_camera_obs=False,
            has_renderer=False,
            has_offscreen_renderer=False,
            render_camera=None,
            control_freq=CONTROL_FREQ,
            lite_physics=True,
            horizon=10**9,
            ignore_done=True,  # episodes are OptionEnv's business, never robosuite's
            hard_reset=False,  # ~2 ms resets instead of ~400 ms
            camera_names="agentview",
            renderer="mujoco",
        )
        defaults.update(kwargs)
        super().__init__(
            robots=robots,
            controller_configs=controller_configs if controller_configs is not None else kinova3_osc_config(),
            initialization_noise=initialization_noise,
            seed=seed,
            **defaults,
        )

    # --- model ---------------------------------------------------------------

    def _load_robots(self):
        for idx, (name, config) in enumerate(zip(self.robot_names, self.robot_configs)):
            cls = ROBOT_CLASS_MAPPING[name]
            if self.cache_action_limits and cls is FixedBaseRobot:
                cls = CachedLimitsRobot
            self.robots[idx] = cls(robot_type=name, idn=idx, **config)
            self.robots[idx].load_model()

    def _load_objects(self) -> list[MujocoObject]:
        """The scene's objects (and its placement initializer, if it uses one)."""
        raise NotImplementedError

    def _load_model(self):
        super()._load_model()
        robot = self.robots[0]
        robot.robot_model.set_base_xpos(robot.robot_model.base_xpos_offset["table"](self.table_full_size[0]))

        arena = TableArena(
            table_full_size=self.table_full_size, table_friction=TABLE_FRICTION, table_offset=self.table_offset
        )
        arena.set_origin([0, 0, 0])
        self.model = ManipulationTask(
            mujoco_arena=arena,
            mujoco_robots=[r.robot_model for r in self.robots],
            mujoco_objects=self._load_objects(),
        )

    def _setup_references(self):
        super()._setup_references()
        self.table_top_id = self.sim.model.site_name2id("table_top")

    def _setup_observables(self):
        observables = super()._setup_observables() if self.use_observables else OrderedDict()
        return observables

    # --- robosuite task hooks ------------------------------------------------

    def reward(self, action=None):
        return 0.0  # rewards come from the option's task, not from robosuite

    def _check_success(self):
        return False

    def visualize(self, vis_settings):
        pass  # no renderer: skip robosuite's site recolouring


class Kinova3CupEnv(Kinova3TableEnv):
    """The table scene with a green cup and a green target marker.

    ``contents`` (-1 empty, 0 none, 1 full) is drawn per reset from :attr:`rng`
    and sets the cup mass.
    """

    def __init__(self, *args, **kwargs):
        self.contents = 0
        self._cup_unit_inertia = None
        self.cup = None
        self.target = None
        super().__init__(*args, **kwargs)

    # --- model ---------------------------------------------------------------

    def _load_objects(self) -> list[MujocoObject]:
        self.cup = CylinderObject(
            name="cup",
            size=[CUP_RADIUS, CUP_HALF_HEIGHT],
            rgba=list(CUP_RGBA),
            friction=[1.5, 0.01, 0.001],
            density=CUP_MASS[0] / (np.pi * CUP_RADIUS**2 * 2 * CUP_HALF_HEIGHT),
        )
        self.target = CylinderObject(
            name="target",
            size=[TARGET_RADIUS, TARGET_HALF_HEIGHT],
            rgba=list(TARGET_RGBA),
            obj_type="visual",
            joints=None,
        )
        self.placement_initializer = SeparatedUniformSampler(
            name="CupTargetSampler",
            mujoco_objects=[self.cup, self.target],
            x_range=PLACEMENT_X,
            y_range=PLACEMENT_Y,
            rotation=(-np.pi, np.pi),
            ensure_object_boundary_in_range=False,
            ensure_valid_placement=True,
            reference_pos=self.table_offset,
            z_offset=0.0,
            rng=self.rng,
        )
        return [self.cup, self.target]

    def _setup_references(self):
        super()._setup_references()
        self.cup_body_id = self.sim.model.body_name2id(self.cup.root_body)
        self.target_body_id = self.sim.model.body_name2id(self.target.root_body)
        self.cup_qpos_addr = self.sim.model.get_joint_qpos_addr(self.cup.joints[0])
        self.cup_qvel_addr = self.sim.model.get_joint_qvel_addr(self.cup.joints[0])

    # --- reset ---------------------------------------------------------------

    def set_contents(self, contents: int) -> None:
        """What the cup holds (-1 empty, 0 none, 1 full); a full cup is heavier."""
        contents = int(contents)
        if contents not in CUP_MASS:
            raise ValueError(f"cup contents must be one of {CUP_CONTENTS}, got {contents}")
        self.contents = contents
        model = self.sim.model
        if getattr(self, "_cup_unit_inertia", None) is None:  # inertia per kg of the cylinder, from the model
            self._cup_unit_inertia = model.body_inertia[self.cup_body_id] / model.body_mass[self.cup_body_id]
        model.body_mass[self.cup_body_id] = CUP_MASS[contents]
        model.body_inertia[self.cup_body_id] = self._cup_unit_inertia * CUP_MASS[contents]

    def set_target(self, pos) -> None:
        self.sim.model.body_pos[self.target_body_id] = np.asarray(pos, dtype=np.float64)

    def _reset_internal(self):
        super()._reset_internal()
        if self.deterministic_reset:
            return
        self.placement_initializer.rng = self.rng
        placements = self.placement_initializer.sample()
        cup_pos, cup_quat, _ = placements[self.cup.name]
        self.sim.data.set_joint_qpos(self.cup.joints[0], np.concatenate([np.array(cup_pos), np.array(cup_quat)]))
        target_pos, _, _ = placements[self.target.name]
        target = np.array(target_pos, dtype=np.float64)
        target[2] = self.table_offset[2] + TARGET_HALF_HEIGHT
        self.set_target(target)
        self.set_contents(CUP_CONTENTS[int(self.rng.integers(len(CUP_CONTENTS)))])

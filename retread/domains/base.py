"""What every domain provides, and the one option environment they all share.

A domain is a simulator (:class:`Simulator`), a feature layout, the five (or
more) :class:`~retread.skills.option.OptionSpec` and, per option, the *origin
stager* an independent trainer would use to put the simulator in a start state
satisfying INIT. :class:`OptionEnv` turns (simulator, spec, start distribution,
task) into a Gymnasium env. Training, adaptation and the executor all go
through it, so TERM, maintenance and the environment constraints are checked
by one piece of code.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import gymnasium as gym
import numpy as np

from retread.errors import RetreadError, choose
from retread.skills.features import FeatureLayout
from retread.skills.option import TERM_BONUS, OptionSpec
from retread.skills.residual import View

Stager = Callable[["Simulator", np.random.Generator], None]

#: why an episode of a task that asks more than TERM ended: TERM held first, where a plan would have ended the option
TERM_TOO_SOON = "term_too_soon"
#: why a training episode ended: the option broke its spec's ``training_constraint``
CARELESS = "careless"


class Simulator(ABC):
    """One physics scene. Observations are the same for every option of a domain."""

    layout: FeatureLayout
    observation_space: gym.spaces.Box
    action_space: gym.spaces.Box

    @abstractmethod
    def new_scene(self, rng: np.random.Generator) -> None:
        """Start a fresh episode scene (object/target placement from ``rng``)."""

    @abstractmethod
    def step(self, action: np.ndarray) -> None:
        """Advance one control step."""

    @abstractmethod
    def observation(self) -> np.ndarray: ...

    @abstractmethod
    def features(self) -> np.ndarray:
        """Current state as a flat vector in :attr:`layout`."""

    @abstractmethod
    def get_state(self) -> np.ndarray:
        """Everything needed to restore this exact state, as one flat float vector."""

    @abstractmethod
    def set_state(self, state: np.ndarray) -> None:
        """Restore a state from :meth:`get_state`; raise ValueError if it is from another model."""

    @abstractmethod
    def violations(self) -> tuple[str, ...]:
        """Names of the environment constraints violated now (collision, cup tipped, ...)."""

    def at_rest(self, state: np.ndarray) -> np.ndarray:
        """``state`` with every velocity zeroed: does the next option fail because this one ends moving?
        A simulator without velocities returns it unchanged."""
        return np.array(state, dtype=np.float64)

    def close(self) -> None:
        pass


# --- start distributions -------------------------------------------------


class StartDistribution(ABC):
    """Where an episode of an option starts. ``fresh_scene`` False keeps the current scene."""

    fresh_scene = True

    @abstractmethod
    def stage(self, env: "OptionEnv", rng: np.random.Generator) -> None: ...

    def describe(self) -> str:
        return type(self).__name__


class OwnOrigin(StartDistribution):
    """The option's own origin stager: how it was trained independently."""

    def stage(self, env, rng):
        env.domain.origin_stager(env.option_spec.name)(env.sim, rng)

    def describe(self):
        return "own-origin"


class BroadInit(StartDistribution):
    """A wide sampler over INIT, used to probe where a policy is competent."""

    def stage(self, env, rng):
        env.domain.probe_stager(env.option_spec.name)(env.sim, rng)

    def describe(self):
        return "broad-init"


class StatePool(StartDistribution):
    """Start from one of a given set of saved simulator states (e.g. an upstream result set)."""

    def __init__(self, states: np.ndarray):
        states = np.atleast_2d(np.asarray(states, dtype=np.float64))
        if len(states) == 0:
            raise ValueError("StatePool needs at least one state")
        self.states = states

    def stage(self, env, rng):
        env.sim.set_state(self.states[rng.integers(len(self.states))])

    def describe(self):
        return f"pool({len(self.states)})"


class Mixture(StartDistribution):
    def __init__(self, parts: Sequence[tuple[StartDistribution, float]]):
        self.parts = [p for p, _ in parts]
        weights = np.asarray([w for _, w in parts], dtype=float)
        self.weights = weights / weights.sum()

    def stage(self, env, rng):
        self.parts[rng.choice(len(self.parts), p=self.weights)].stage(env, rng)

    def describe(self):
        return "mix(" + ", ".join(f"{p.describe()}:{w:.2f}" for p, w in zip(self.parts, self.weights)) + ")"


class Continue(StartDistribution):
    """Keep the simulator where the previous option left it (the executor's case)."""

    fresh_scene = False

    def stage(self, env, rng):
        pass

    def describe(self):
        return "continue"


# --- tasks: what an episode rewards and counts as success ----------------


class OptionTask:
    """The option's own task: shaping toward its object/target, success = TERM (paper eq. 1).

    Reward per step: ``-scale * tanh(shaping_scale * d)^2 + progress_weight * (d_before - d)``,
    plus :meth:`success_bonus` (TERM_BONUS) on success. A step that breaks a constraint also pays the shaping of standing still
    where it is for the rest of the horizon: ending an episode that way is never better than carrying
    on, and near the goal the lost TERM bonus, not fear of a huge penalty, is what teaches care.
    """

    scale = 1.0
    asks_more_than_term = False  # True: success is TERM and more, so TERM alone ends an episode as a failure

    def __init__(self, spec: OptionSpec):
        self.spec = spec
        self.shaping_scale = spec.shaping_scale
        self.progress_weight = spec.progress_weight

    def distance(self, features) -> float:
        return float(self.spec.distance(features))

    def reward(self, distance: float, previous_distance: float, bonus: float, steps_forfeited: int = 0) -> float:
        """A step's reward; ``bonus`` is :meth:`success_bonus` on the step that succeeds, else 0."""
        shaped = -self.scale * math.tanh(self.shaping_scale * distance) ** 2
        progress = self.progress_weight * (previous_distance - distance)
        return shaped * (1 + steps_forfeited) + progress + bonus

    def success_bonus(self, features) -> float:
        """What succeeding in ``features`` is worth (paper eq. 1: TERM_BONUS wherever TERM holds)."""
        return TERM_BONUS

    def success(self, features) -> bool:
        return bool(self.spec.term(features))

    def describe(self) -> str:
        return "term"


# --- the env ---------------------------------------------------------------


@dataclass
class EpisodeStart:
    features: np.ndarray
    state: np.ndarray


class OptionEnv(gym.Env):
    """A Gymnasium env for one option of a domain.

    ``terminated`` is True on success (task success, normally TERM), on an
    environment-constraint violation, on a maintenance violation and, for a
    task that asks more than TERM, on TERM without it (:data:`TERM_TOO_SOON`),
    and, when ``training``, on breaking the spec's ``training_constraint``
    (:data:`CARELESS`); ``truncated`` on the horizon. ``info`` carries ``is_success``,
    ``violation`` (None or a reason) and, at episode end, the start and end
    features/states that the training recorder turns into origin/result sets.
    """

    metadata = {"render_modes": []}
    max_stage_tries = 100

    def __init__(
        self,
        domain: "Domain",
        option: str,
        *,
        sim: Simulator | None = None,
        start: StartDistribution | None = None,
        task: OptionTask | None = None,
        horizon: int | None = None,
        training: bool = False,
    ):
        self.domain = domain
        self.option_spec = domain.spec(option)  # not `spec`: Gymnasium owns that name
        self.sim = sim if sim is not None else domain.make_simulator()
        self.start = start or OwnOrigin()
        self.task = task or OptionTask(self.option_spec)
        self.horizon = horizon or self.option_spec.horizon
        self.constraint = self.option_spec.training_constraint if training else None
        self.observation_space = self.sim.observation_space
        self.action_space = self.sim.action_space
        self._layout = self.sim.layout
        self._rng = np.random.default_rng()
        self._t = 0
        self.episode_start: EpisodeStart | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        start = (options or {}).get("start", self.start)
        for _ in range(self.max_stage_tries):
            if start.fresh_scene:
                self.sim.new_scene(self._rng)
            start.stage(self, self._rng)
            features = self.sim.features()
            if self.option_spec.holds("init", self._layout.view(features)) and not self.sim.violations():
                break
            if not start.fresh_scene:
                break  # continuing: the caller (executor) decides what a failed INIT means
        else:
            raise RuntimeError(
                f"{start.describe()} did not produce a state satisfying INIT of {self.option_spec.signature} "
                f"in {self.max_stage_tries} tries"
            )
        self._t = 0
        self._distance = self.task.distance(self._layout.view(features))
        self.episode_start = EpisodeStart(features, self.sim.get_state())
        return self.sim.observation(), {"features": features, "init_holds": bool(self.option_spec.holds("init", self._layout.view(features)))}

    def step(self, action):
        self.sim.step(np.asarray(action, dtype=np.float64))
        self._t += 1
        features = self.sim.features()
        view = self._layout.view(features)
        success = self.task.success(view)
        violated = self.sim.violations()
        violation = None
        if violated:
            violation = violated[0]
        elif not success and self.task.asks_more_than_term and self.option_spec.holds("term", view):
            # a task that asks more than TERM (a result method's): a plan ends the option here, so training does too
            violation = TERM_TOO_SOON
        elif not success and not self.option_spec.holds("maintain", view):
            violation = "maintenance"
        elif not success and self.constraint is not None and not self.constraint(view):
            violation = CARELESS
        success = success and violation is None
        distance = self.task.distance(view)
        forfeited = max(0, self.horizon - self._t) if violation is not None else 0
        reward = self.task.reward(distance, self._distance, self.task.success_bonus(view) if success else 0.0, forfeited)
        self._distance = distance
        terminated = success or violation is not None
        truncated = not terminated and self._t >= self.horizon
        info = {"is_success": success, "violation": violation, "features": features}
        if terminated or truncated:
            info["start_features"] = self.episode_start.features
            info["start_state"] = self.episode_start.state
            info["end_state"] = self.sim.get_state()
            info["steps"] = self._t
        return self.sim.observation(), float(reward), bool(terminated), bool(truncated), info

    def rng_state(self) -> dict:
        """The env's own generator state (scene and start draws), for exact resume."""
        return self._rng.bit_generator.state

    def set_rng_state(self, state: dict) -> None:
        self._rng.bit_generator.state = state

    def close(self):
        self.sim.close()


# --- the domain ----------------------------------------------------------------


class Domain(ABC):
    """A simulator family with its option definitions and origin stagers."""

    name: str
    layout: FeatureLayout
    option_names: tuple[str, ...]
    #: a few words the CLI's ``--domain`` help gives after the name: what simulates it, what it is for
    summary: str = ""

    @abstractmethod
    def make_simulator(self, seed: int | None = None) -> Simulator: ...

    @abstractmethod
    def option_specs(self) -> Mapping[str, OptionSpec]: ...

    @abstractmethod
    def origin_stagers(self) -> Mapping[str, Stager]:
        """Per option, how an independent trainer stages its start states (the origin sampler)."""

    @abstractmethod
    def probe_stagers(self) -> Mapping[str, Stager]:
        """Per option, a broad sampler over INIT, to probe where a policy is competent."""

    def spaces(self) -> tuple[gym.spaces.Box, gym.spaces.Box]:
        """(observation space, action space) every option policy of this domain must have."""
        sim = self.make_simulator()
        try:
            return sim.observation_space, sim.action_space
        finally:
            sim.close()

    def spec(self, option: str) -> OptionSpec:
        return self.option_specs()[choose("option", option, self.option_names)]

    def origin_stager(self, option: str) -> Stager:
        return self.origin_stagers()[choose("option", option, self.option_names)]

    def probe_stager(self, option: str) -> Stager:
        return self.probe_stagers()[choose("option", option, self.option_names)]

    @abstractmethod
    def facts(self, features: np.ndarray) -> dict[str, bool]:
        """Symbolic abstraction of one state for the planner (e.g. holding, lifted, placed)."""

    def settle_action(self, features: np.ndarray) -> np.ndarray | None:
        """The next action while the scene settles after a failed option, before the plan is made again from where
        it then stands; None ends the settling (the default: the plan is made at once)."""
        return None

    def oracle_embedding(self, features) -> np.ndarray:
        """The space the oracle compares states in (default: every feature).

        Override to express states relative to the objects that matter, so that
        the absolute placement of a scene does not count as a difference.
        """
        return np.atleast_2d(features.array)

    def start_pose(self, option: str, features) -> tuple[np.ndarray, np.ndarray]:
        """The pose (position, wxyz quaternion) by which a start of ``option`` is judged.

        Default: the absolute end-effector pose, as in the paper. A domain with
        randomised object placement overrides it with the pose in the frame that
        matters to ``option`` (e.g. the gripper relative to the cup), so a pose
        taken from one scene means the same in another.
        """
        return features["ee_pos"], features["ee_quat"]

    def residual_view(self, source: "Domain", option: str) -> dict:
        """The settings (JSON) of a view that shows this domain's ``option`` to ``source``'s policy of it, for residual
        reuse (:mod:`retread.skills.residual`): kept with the run and its zoo entry, and turned into the view by
        :meth:`make_view`. Default: no view, refused."""
        raise RetreadError(f"{self.name} has no view of {option} for {source.name}'s policy; reuse that policy as it "
                           "is (drop --residual)")

    def make_view(self, settings: dict) -> tuple[View, np.ndarray]:
        """(the view, the residual's scale per action dimension) from :meth:`residual_view`'s settings."""
        raise RetreadError(f"{self.name} has no residual views")

    @property
    def zoo_dir(self) -> Path:
        return Path(__file__).resolve().parent.parent / "zoo" / self.name

    @property
    def config_path(self) -> Path:
        return Path(__file__).resolve().parent.parent / "configs" / f"{self.name}.yml"

    def make_env(self, option: str, **kwargs) -> OptionEnv:
        return OptionEnv(self, option, **kwargs)

"""A two-option domain outside the package, as a user would write one: a pointer on a line and a button.

``approach(button)`` moves the pointer next to the button, ``press(button)`` presses it; the task
``press_button(button)`` plans approach → press. Everything here is defined at module level, so the spawn workers
of ``plan_and_execute(..., workers=2)`` can be given the registrations (see tests/test_api.py).
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from retread.domains.base import Domain, Simulator
from retread.planning.htn import OptionSchema, TaskSpec
from retread.skills.features import FeatureLayout
from retread.skills.option import OptionSpec

STEP = 0.2  # pointer travel per step at |action| = 1
NEAR = 0.15  # the pointer is near the button within this distance

LAYOUT = FeatureLayout.of([("ee_pos", 3), ("ee_quat", 4), ("button_pos", 3), ("pressed", 1)])


class PointerSimulator(Simulator):
    """State: pointer x, button b, pressed. Action: (move, press): x += STEP * move; press > 0 near b presses it."""

    layout = LAYOUT
    observation_space = gym.spaces.Box(-2.0, 2.0, (3,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def __init__(self):
        self.x, self.b, self.pressed = 0.0, 0.0, 0.0

    def new_scene(self, rng):
        self.b, self.x, self.pressed = rng.uniform(-0.5, 0.5), rng.uniform(-1.0, 1.0), 0.0

    def step(self, action):
        move, press = np.clip(action, -1.0, 1.0)
        self.x = float(np.clip(self.x + STEP * move, -1.0, 1.0))
        if press > 0 and abs(self.x - self.b) < NEAR:
            self.pressed = 1.0

    def observation(self):
        return np.array([self.x, self.b, self.pressed], dtype=np.float32)

    def features(self):
        return LAYOUT.pack(ee_pos=[self.x, 0, 0], ee_quat=[1, 0, 0, 0], button_pos=[self.b, 0, 0], pressed=self.pressed)

    def get_state(self):
        return np.array([self.x, self.b, self.pressed])

    def set_state(self, state):
        if len(state) != 3:
            raise ValueError(f"a pointer state has 3 numbers, got {len(state)}")
        self.x, self.b, self.pressed = (float(v) for v in state)

    def violations(self):
        return ()


def _gap(f):
    return np.abs(f["ee_pos"][..., 0] - f["button_pos"][..., 0])


def near(f):
    return _gap(f) < NEAR


def pressed(f):
    return f["pressed"] > 0.5


SPECS = {
    "approach": OptionSpec("approach", ("button",), init=lambda f: ~pressed(f), term=near, distance=_gap, horizon=20),
    "press": OptionSpec("press", ("button",), init=lambda f: near(f) & ~pressed(f), term=pressed,
                        distance=lambda f: 1.0 - f["pressed"], horizon=10),
}


def _place_pointer(sim, rng, gap_low, gap_high):
    sim.x = float(np.clip(sim.b + rng.choice([-1, 1]) * rng.uniform(gap_low, gap_high), -1.0, 1.0))


class PointerDomain(Domain):
    """``name`` "toy"; trained options go to ``zoo_dir`` (a test's temporary folder), hyperparameters from toy.yml."""

    name = "toy"
    layout = LAYOUT
    option_names = ("approach", "press")

    def __init__(self, zoo_dir: Path):
        self._zoo_dir = Path(zoo_dir)

    @property
    def zoo_dir(self) -> Path:
        return self._zoo_dir

    @property
    def config_path(self) -> Path:
        return Path(__file__).with_name("toy.yml")

    def make_simulator(self, seed=None):
        return PointerSimulator()

    def option_specs(self):
        return SPECS

    def origin_stagers(self):
        return {"approach": lambda sim, rng: _place_pointer(sim, rng, 0.2, 0.35),
                "press": lambda sim, rng: _place_pointer(sim, rng, 0.0, 0.03)}

    def probe_stagers(self):
        return {"approach": lambda sim, rng: _place_pointer(sim, rng, 0.0, 0.6),
                "press": lambda sim, rng: _place_pointer(sim, rng, 0.0, NEAR)}

    def facts(self, features):
        view = LAYOUT.view(features)
        return {"near": bool(near(view)), "pressed": bool(pressed(view))}


# --- the planner's side: the options' symbolic models and the task --------------------------------------------

APPROACH = OptionSchema("approach", ("obj",), pre=(), eff=(("near", ("obj",), True),))
PRESS = OptionSchema("press", ("obj",), pre=(("near", ("obj",), True),), eff=(("pressed", ("obj",), True),))


def m_already_pressed(state, button):
    return [] if state.pressed[button] else False


def m_press(state, button):
    return [("achieve_near", button), ("press", button)]


def m_already_near(state, button):
    return [] if state.near[button] else False


def m_approach(state, button):
    return [("approach", button)]


PRESS_BUTTON = TaskSpec(
    name="press_button",
    params=("button",),
    default_args=("button",),
    facts=(("near", "near", ("button",)), ("pressed", "pressed", ("button",))),
    option_roles=(("approach", ("button",)), ("press", ("button",))),
    goal=(("pressed", True),),
    methods=(("press_button", (m_already_pressed, m_press)), ("achieve_near", (m_already_near, m_approach))),
)

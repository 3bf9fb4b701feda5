"""Defaults shared by the command line and the library, in one place; importing this module costs nothing."""

from pathlib import Path

#: the robot (robosuite + MuJoCo); ``kinematic`` is the fast numpy domain for tests and quick demos
DEFAULT_DOMAIN = "kinova3"
#: the task the commands plan when none is named
DEFAULT_TASK = "pick_place"
#: where training runs, evaluation ledgers and figures go, relative to the working directory
RUNS_DIR = Path("runs")

#: the overlap estimator that gives a pair's verdict, and the overlap at or above which a pair is composable
DEFAULT_ESTIMATOR = "competence"
DEFAULT_THRESHOLD = 0.8

#: how ``run`` repairs what is not composable (``auto``: the plan-level repair)
DEFAULT_METHOD = "auto"
#: the task success the plan-level repair aims for (``retread repair --target``, ``run --method auto``)
DEFAULT_TARGET = 0.9
#: env steps ``run`` and ``repair`` may train repairs for; 0: only the repairs the zoo has
DEFAULT_REPAIR_BUDGET = 0
#: env steps one adaptation may train for (``retread adapt``, ``evaluate --train-missing``)
DEFAULT_ADAPTATION_BUDGET = 50_000
#: episodes ``adapt`` measures the pair's success on, before and after
DEFAULT_MEASURE_EPISODES = 200

#: episodes ``run`` executes, and how many times an episode may replan
DEFAULT_EPISODES = 20
DEFAULT_MAX_REPLANS = 2
#: the paper's protocol: sets per sequence, episodes per set
DEFAULT_SETS = 100
DEFAULT_EPISODES_PER_SET = 10

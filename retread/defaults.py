"""Defaults shared by the command line and the library, in one place; importing this module costs nothing."""

#: the robot (robosuite + MuJoCo); ``kinematic`` is the fast numpy domain for tests and quick demos
DEFAULT_DOMAIN = "kinova3"
#: the task success the plan-level repair aims for (``retread repair --target``, ``run --method auto``)
DEFAULT_TARGET = 0.9

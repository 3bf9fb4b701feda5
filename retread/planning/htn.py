"""HTN planning over the options' symbolic INIT/TERM facts, with GTPyhop.

A domain's abstraction function turns a simulator state into a flat dict of
boolean facts (``{"near": True, "holding": False, ...}``). :func:`plan` turns
such a dict into the sequence of options that accomplishes a task from there:
``plan("pick_place", facts)`` -> ``[reach(cup), grasp(cup), ...]``. Facts that
already hold are skipped, so planning from the symbolic state reached after
any prefix of a plan gives the rest of that plan, and an empty list means the
task is already accomplished (a task that cannot be accomplished raises).

The semantics live in one place, :data:`OPTIONS`: each option's INIT facts are
its action's preconditions and its TERM facts are the action's effects. Options
are schemas over objects (``reach(obj)``), so the door task reuses ``reach``
and ``grasp`` unchanged, with ``handle`` for ``obj``. The GTPyhop actions,
:func:`option_effects` and :func:`simulate_plan` are all derived from it.
The task methods are written by hand, one task per sub-goal
(``achieve_near``, ``achieve_holding``, ``achieve_lifted``, ...), each with an
"already achieved" alternative; the search backtracks across alternatives.

A new task (or a new domain's options) is declared, not written into these
tables: :func:`register_option` gives the planner an option's symbolic model
(an :class:`OptionSchema`), :func:`register_task` a task (a :class:`TaskSpec`:
its facts, its options, its goal and its HTN methods). Both are remembered for
the worker processes of ``plan_and_execute(..., workers=N)`` and ``evaluate``.

GTPyhop keeps process-wide state (the current domain, verbosity, strategy), so
every call here sets all three under a lock and restores them afterwards.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import threading
from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from retread.defaults import DEFAULT_DOMAIN
from retread.errors import RetreadError, choose, did_you_mean
from retread.registrations import remember

# GTPyhop prints a banner on import (unless GTPYHOP_QUIET=true in the env).
with contextlib.redirect_stdout(io.StringIO()):
    import gtpyhop
    import gtpyhop.main as _gtp  # the planner reads ITS globals, not the package's copies

__all__ = [
    "PlanStep",
    "OptionSchema",
    "TaskSpec",
    "OPTIONS",
    "TASKS",
    "PICK_PLACE",
    "OPEN_DOOR",
    "register_option",
    "register_task",
    "task_names",
    "task_facts",
    "plan",
    "option_effects",
    "option_preconditions",
    "simulate_plan",
    "goal_reached",
]

#: GTPyhop 2.0 strategy: iterative DFS that backtracks across task methods.
#: ("iterative_greedy", GTPyhop's import-time default, commits to the first
#: applicable method and fails where a shortcut method does not pan out.)
_STRATEGY = "iterative_dfs_backtracking"


# --- plan steps ------------------------------------------------------------


@dataclass(frozen=True)
class PlanStep:
    """One option invocation, e.g. ``reach(cup)``."""

    option: str
    args: tuple[str, ...]

    def __str__(self) -> str:
        return f"{self.option}({', '.join(self.args)})"


# --- option semantics (the single source of truth) --------------------------

# A literal is (state variable, roles, value): e.g. ("above", ("obj", "dest"), True)
# reads state.above[(cup, target)] with obj=cup, dest=target. Unary state
# variables are keyed by the object itself, others by the tuple of objects
# (GTPyhop's usual convention).
Literal = tuple[str, tuple[str, ...], bool]


@dataclass(frozen=True)
class OptionSchema:
    """An option's symbolic model: INIT = ``pre``, TERM = ``eff``.

    ``derived`` binds extra roles through rigid relations of the state, e.g.
    ``("handle", "handle_of", "door")``: the handle is ``state.handle_of[door]``.
    """

    name: str
    params: tuple[str, ...]
    pre: tuple[Literal, ...]
    eff: tuple[Literal, ...]
    derived: tuple[tuple[str, str, str], ...] = ()


def _lits(*lits: Literal) -> tuple[Literal, ...]:
    return tuple(lits)


OPTIONS: dict[str, OptionSchema] = {
    s.name: s
    for s in (
        OptionSchema("reach", ("obj",),
                     pre=_lits(("holding", ("obj",), False)),
                     eff=_lits(("near", ("obj",), True))),
        OptionSchema("grasp", ("obj",),
                     pre=_lits(("near", ("obj",), True)),
                     eff=_lits(("holding", ("obj",), True))),
        OptionSchema("lift", ("obj",),
                     pre=_lits(("holding", ("obj",), True)),
                     eff=_lits(("lifted", ("obj",), True))),
        OptionSchema("carry", ("obj", "dest"),
                     pre=_lits(("holding", ("obj",), True), ("lifted", ("obj",), True)),
                     eff=_lits(("above", ("obj", "dest"), True))),
        OptionSchema("place", ("obj", "dest"),
                     pre=_lits(("holding", ("obj",), True), ("lifted", ("obj",), True),
                               ("above", ("obj", "dest"), True)),
                     eff=_lits(("placed", ("obj", "dest"), True), ("holding", ("obj",), False),
                               ("lifted", ("obj",), False))),
        OptionSchema("turn", ("obj",),
                     pre=_lits(("holding", ("obj",), True)),
                     eff=_lits(("turned", ("obj",), True))),
        OptionSchema("pull", ("door",),
                     pre=_lits(("holding", ("handle",), True), ("turned", ("handle",), True)),
                     eff=_lits(("open", ("door",), True)),
                     derived=(("handle", "handle_of", "door"),)),
    )
}

# Every applied action bumps this counter, so no action is ever "idempotent"
# in GTPyhop's sense (an action that leaves the state equal is silently
# dropped from the plan); the plan is then exactly the actions applied.
_CLOCK = "_clock"


def _key(objs: Sequence[str]):
    return objs[0] if len(objs) == 1 else tuple(objs)


def _get(state, var: str, objs: Sequence[str]) -> bool:
    return bool(getattr(state, var, {}).get(_key(objs), False))  # closed world


def _bind(schema: OptionSchema, state, args: Sequence[str]) -> dict[str, str] | None:
    if len(args) != len(schema.params):
        return None
    binding = dict(zip(schema.params, args))
    for role, relation, of in schema.derived:
        obj = getattr(state, relation, {}).get(binding[of])
        if obj is None:
            return None
        binding[role] = obj
    return binding


def _make_action(schema: OptionSchema) -> Callable:
    def action(state, *args):
        binding = _bind(schema, state, args)
        if binding is None:
            return False
        for var, roles, value in schema.pre:
            if _get(state, var, [binding[r] for r in roles]) != value:
                return False
        for var, roles, value in schema.eff:
            if not hasattr(state, var):
                setattr(state, var, {})
            getattr(state, var)[_key([binding[r] for r in roles])] = value
        setattr(state, _CLOCK, getattr(state, _CLOCK, 0) + 1)
        return state

    # GTPyhop names an action after its function: the option's name.
    action.__name__ = action.__qualname__ = schema.name
    action.__doc__ = f"GTPyhop action for option {schema.name}({', '.join(schema.params)})."
    return action


_ACTIONS: dict[str, Callable] = {name: _make_action(s) for name, s in OPTIONS.items()}


def register_option(schema: OptionSchema) -> None:
    """Give the planner the symbolic model of an option: its INIT facts (``pre``) and TERM facts (``eff``).

    Only an option that no built-in schema models needs it (a new domain's): ``OptionSchema("press", ("obj",),
    pre=(("near", ("obj",), True),), eff=(("pressed", ("obj",), True),))``. The option's numeric INIT and TERM
    are its domain's :class:`~retread.skills.option.OptionSpec`; the two must agree. Register an option before
    the tasks that use it; registering a name again replaces it.
    """
    OPTIONS[schema.name] = schema
    _ACTIONS[schema.name] = _make_action(schema)
    remember(register_option, schema)


# --- task methods (HTN) ----------------------------------------------------


def _holds(state, var: str, *objs: str) -> bool:
    return _get(state, var, objs)


def _already(var: str):
    """A method that decomposes a sub-goal into nothing when it already holds."""

    def method(state, *objs):
        return [] if _holds(state, var, *objs) else False

    method.__name__ = method.__qualname__ = f"m_already_{var}"  # the module-level name: pickles by reference
    return method


# shared by both domains: getting hold of an object (cup or handle)
m_already_near = _already("near")


def m_reach(state, obj):
    return [("reach", obj)]


m_already_holding = _already("holding")


def m_grasp(state, obj):
    return [("achieve_near", obj), ("grasp", obj)]


# pick_place
m_already_lifted = _already("lifted")


def m_lift(state, obj):
    return [("achieve_holding", obj), ("lift", obj)]


m_already_above = _already("above")


def m_carry(state, obj, dest):
    return [("achieve_lifted", obj), ("carry", obj, dest)]


m_already_placed = _already("placed")


def m_place_now(state, obj, dest):
    """Shortcut: already holding it over the target, so just place it.

    Not enough when the cup is held low (not lifted): ``place`` then fails its
    INIT and the planner backtracks to :func:`m_pick_place`.
    """
    if _holds(state, "holding", obj) and _holds(state, "above", obj, dest):
        return [("place", obj, dest)]
    return False


def m_pick_place(state, obj, dest):
    """Achieve each INIT fact of ``place`` in turn, then place."""
    return [
        ("achieve_holding", obj),
        ("achieve_lifted", obj),
        ("achieve_above", obj, dest),
        ("place", obj, dest),
    ]


# open_door
m_already_open = _already("open")
m_already_turned = _already("turned")


def m_turn(state, handle):
    return [("achieve_holding", handle), ("turn", handle)]


def m_open_door(state, door):
    handle = state.handle_of.get(door)
    if handle is None:
        return False
    return [("achieve_holding", handle), ("achieve_turned", handle), ("pull", door)]


# --- tasks -----------------------------------------------------------------

# (task or sub-goal, its methods in the order GTPyhop tries them)
Methods = tuple[tuple[str, tuple[Callable, ...]], ...]


@dataclass(frozen=True)
class TaskSpec:
    """A top-level task: its symbolic abstraction, its options, its goal and its HTN methods.

    ``facts`` binds each flat fact name (as the domain's ``facts()`` reports it) to a state variable and task
    roles; ``option_roles`` says which task roles each option of the task is called with (every option needs an
    :class:`OptionSchema`); ``goal`` is the facts that must hold at the end; ``methods`` decompose the task and
    its sub-goals into options, each method a top-level function ``(state, *args) -> list of (task or option,
    *args)``, or ``False`` where it does not apply (see :data:`PICK_PLACE` and the ``m_*`` methods it reuses);
    ``requires`` lists consistency rules ``(fact, needed fact, why)`` that hold in every state the options can
    produce (see :func:`_check_consistent`).
    """

    name: str
    params: tuple[str, ...]
    default_args: tuple[str, ...]
    facts: tuple[tuple[str, str, tuple[str, ...]], ...]
    option_roles: tuple[tuple[str, tuple[str, ...]], ...]
    goal: tuple[tuple[str, bool], ...]
    methods: Methods
    requires: tuple[tuple[str, str, str], ...] = ()
    constants: tuple[tuple[str, str], ...] = ()  # extra roles with fixed objects
    rigid: tuple[tuple[str, str, str], ...] = ()  # (relation, from role, to role)
    default_domain: str | None = None  # the domain it runs in when none is named (None: retread's default)

    @property
    def fact_names(self) -> tuple[str, ...]:
        return tuple(f for f, _, _ in self.facts)

    @property
    def options(self) -> tuple[str, ...]:
        return tuple(o for o, _ in self.option_roles)

    def signature(self) -> str:
        return f"{self.name}({', '.join(self.params)})"

    def roles(self, args: Sequence[str]) -> dict[str, str]:
        return {**dict(zip(self.params, args)), **dict(self.constants)}

    @cached_property
    def domain(self) -> gtpyhop.Domain:
        """The GTPyhop domain that plans this task: its options' actions and its methods (built when first used)."""
        with _LOCK:
            previous = _gtp.current_domain
            try:
                domain = gtpyhop.Domain(f"retread_{self.name}")  # also makes it GTPyhop's current domain
                gtpyhop.declare_actions(*(_ACTIONS[option] for option in self.options))
                for task, methods in self.methods:
                    gtpyhop.declare_task_methods(task, *methods)
            finally:
                _gtp.current_domain = previous
        return domain

    def __getstate__(self) -> dict:
        # pickled as its declaration (a worker process's copy builds its own GTPyhop domain): the actions do not pickle
        return {k: v for k, v in self.__dict__.items() if k != "domain"}


#: getting hold of an object (cup or handle), shared by both tasks
GET_HOLD_OF: Methods = (
    ("achieve_near", (m_already_near, m_reach)),
    ("achieve_holding", (m_already_holding, m_grasp)),
)
#: ... and bringing it, lifted, above a destination
BRING_ABOVE: Methods = (
    *GET_HOLD_OF,
    ("achieve_lifted", (m_already_lifted, m_lift)),
    ("achieve_above", (m_already_above, m_carry)),
)

PICK_PLACE = TaskSpec(
    name="pick_place",
    params=("item", "target"),
    default_args=("cup", "target"),
    facts=(
        ("near", "near", ("item",)),
        ("holding", "holding", ("item",)),
        ("lifted", "lifted", ("item",)),
        ("above_target", "above", ("item", "target")),
        ("placed", "placed", ("item", "target")),
    ),
    option_roles=(
        ("reach", ("item",)),
        ("grasp", ("item",)),
        ("lift", ("item",)),
        ("carry", ("item", "target")),
        ("place", ("item", "target")),
    ),
    goal=(("placed", True),),
    methods=(("pick_place", (m_already_placed, m_place_now, m_pick_place)), *BRING_ABOVE),
    requires=(
        ("lifted", "holding", "only lift makes it lifted, which needs holding; "
                              "place clears both"),
        ("holding", "near", "only grasp makes it held, which needs near; "
                            "nothing clears near"),
    ),
)

OPEN_DOOR = TaskSpec(
    name="open_door",
    params=("door",),
    default_args=("door",),
    facts=(
        ("near_handle", "near", ("handle",)),
        ("holding_handle", "holding", ("handle",)),
        ("handle_turned", "turned", ("handle",)),
        ("door_open", "open", ("door",)),
    ),
    option_roles=(
        ("reach", ("handle",)),
        ("grasp", ("handle",)),
        ("turn", ("handle",)),
        ("pull", ("door",)),
    ),
    goal=(("door_open", True),),
    methods=(("open_door", (m_already_open, m_open_door)), *GET_HOLD_OF,
             ("achieve_turned", (m_already_turned, m_turn))),
    requires=(
        ("handle_turned", "holding_handle", "only turn turns it, which needs holding; "
                                            "nothing releases the handle"),
        ("holding_handle", "near_handle", "only grasp makes it held, which needs near; "
                                          "nothing clears near"),
    ),
    constants=(("handle", "handle"),),  # every door has one handle, named 'handle'
    rigid=(("handle_of", "door", "handle"),),
    default_domain="kinova3-door",  # the same arm and home pose before robosuite's door: a scene of its own
)

TASKS: dict[str, TaskSpec] = {spec.name: spec for spec in (PICK_PLACE, OPEN_DOOR)}


def register_task(spec: TaskSpec) -> None:
    """Make ``spec`` a task the planner, :func:`retread.predict`, :func:`retread.plan_and_execute`,
    :func:`retread.evaluate` and the CLI know by its name, also in their worker processes.

    Its options need symbolic models (the built-in ones, or :func:`register_option`), and the domain it runs in
    must report its facts. Registering a name again replaces the task.
    """
    for option in spec.options:
        if option not in OPTIONS:
            raise did_you_mean(f"option of task {spec.name!r} (register its OptionSchema with register_option)",
                               option, OPTIONS)
    if spec.name not in dict(spec.methods):
        raise RetreadError(f"task {spec.name!r} has no methods for itself: methods must include "
                           f"({spec.name!r}, (method, ...))")
    spec.domain  # built now: a mistake in the methods shows here, not at the first plan
    TASKS[spec.name] = spec
    remember(register_task, spec)


# --- input checking ----------------------------------------------------------


def _task(task: str) -> TaskSpec:
    return TASKS[choose("task", task, TASKS)]


def _args(spec: TaskSpec, args: Sequence[str] | None) -> tuple[str, ...]:
    if args is None:
        return spec.default_args
    args = tuple(args)
    if len(args) != len(spec.params) or not all(isinstance(a, str) and a for a in args):
        raise RetreadError(
            f"task {spec.signature()} takes {len(spec.params)} object name(s), got {args!r}"
        )
    return args


def _facts(spec: TaskSpec, facts: Mapping[str, object]) -> dict[str, bool]:
    if not isinstance(facts, Mapping):
        raise RetreadError(f"facts for {spec.name} must be a dict of fact -> bool, got {type(facts).__name__}")
    missing = [f for f in spec.fact_names if f not in facts]
    if missing:
        extra = sorted(set(facts) - set(spec.fact_names))
        hint = f"; got unexpected {', '.join(map(repr, extra))}" if extra else ""
        raise RetreadError(
            f"facts for {spec.name} are missing {', '.join(map(repr, missing))}{hint} "
            f"(needs: {', '.join(spec.fact_names)})"
        )
    out = {}
    for f in spec.fact_names:
        v = facts[f]
        if not isinstance(v, (bool, np.bool_)):
            raise RetreadError(f"fact {f!r} for {spec.name} must be a bool, got {v!r}")
        out[f] = bool(v)
    return out  # extra keys are ignored: an abstraction may report more than a task needs


def _inconsistencies(spec: TaskSpec, facts: Mapping[str, bool]) -> list[str]:
    return [
        f"{fact}=True but {needed}=False ({fact} requires {needed}: {why})"
        for fact, needed, why in spec.requires
        if facts[fact] and not facts[needed]
    ]


def _check_consistent(spec: TaskSpec, facts: Mapping[str, bool]) -> None:
    problems = _inconsistencies(spec, facts)
    if problems:
        raise RetreadError(
            f"no plan for {spec.name}: inconsistent facts {_show(facts)}: " + "; ".join(problems)
        )


def _show(facts: Mapping[str, bool]) -> str:
    return "{" + ", ".join(f"{k}={v}" for k, v in facts.items()) + "}"


# --- flat facts <-> GTPyhop state -----------------------------------------


def _to_state(spec: TaskSpec, facts: Mapping[str, bool], args: Sequence[str]):
    roles = spec.roles(args)
    state = gtpyhop.State(f"{spec.name}_state")
    for fact, var, fact_roles in spec.facts:
        if not hasattr(state, var):
            setattr(state, var, {})
        getattr(state, var)[_key([roles[r] for r in fact_roles])] = facts[fact]
    for relation, frm, to in spec.rigid:
        if not hasattr(state, relation):
            setattr(state, relation, {})
        getattr(state, relation)[roles[frm]] = roles[to]
    setattr(state, _CLOCK, 0)
    return state


def _from_state(spec: TaskSpec, state, args: Sequence[str]) -> dict[str, bool]:
    roles = spec.roles(args)
    return {fact: _get(state, var, [roles[r] for r in rs]) for fact, var, rs in spec.facts}


def _grounded(spec: TaskSpec, option: str, args: Sequence[str]) -> tuple[str, ...]:
    """The objects ``option`` is called with in ``spec`` with task ``args``."""
    roles = spec.roles(args)
    return tuple(roles[r] for r in dict(spec.option_roles)[option])


def _flat_literals(spec: TaskSpec, option: str, which: str) -> dict[str, bool]:
    """An option's INIT (``pre``) or TERM (``eff``) literals as flat facts of ``spec``."""
    args = spec.default_args
    schema = OPTIONS[option]
    state = _to_state(spec, {f: False for f in spec.fact_names}, args)
    binding = _bind(schema, state, _grounded(spec, option, args))
    roles = spec.roles(args)
    by_key = {(var, _key([roles[r] for r in rs])): fact for fact, var, rs in spec.facts}
    out = {}
    for var, lit_roles, value in getattr(schema, which):
        key = (var, _key([binding[r] for r in lit_roles]))
        if key not in by_key:  # a domain-authoring error, caught by the tests
            raise AssertionError(f"{option} {which} {var}{lit_roles} has no fact in {spec.name}")
        out[by_key[key]] = value
    return out


# --- running GTPyhop -------------------------------------------------------

_LOCK = threading.RLock()


@contextlib.contextmanager
def _planner(domain: gtpyhop.Domain, strategy: str):
    """Make GTPyhop plan silently in ``domain``; restore its globals afterwards."""
    with _LOCK:
        saved = (_gtp.current_domain, _gtp.verbose, _gtp._current_seek_plan)
        logger = _gtp._get_global_logger()
        handler = getattr(logger, "structured_handler", None)
        n_logged = len(handler.entries) if handler is not None else 0
        try:
            # Assign the module globals directly: gtpyhop.set_verbose_level
            # prints even for level 0, and `gtpyhop.verbose = 0` /
            # `gtpyhop.current_domain = d` only rebind copies in the package.
            _gtp.current_domain = domain
            _gtp.verbose = 0
            gtpyhop.set_recursive_planning(strategy)
            yield
        finally:
            _gtp.current_domain, _gtp.verbose, _gtp._current_seek_plan = saved
            if handler is not None:
                # GTPyhop appends every find_plan's log entries to a global,
                # never-cleared list; drop ours so replanning doesn't leak.
                with handler._lock:
                    del handler.entries[n_logged:]


def _find_plan(spec: TaskSpec, facts: Mapping[str, bool], args: tuple[str, ...],
               strategy: str | None = None):
    state = _to_state(spec, facts, args)
    with _planner(spec.domain, strategy or _STRATEGY):
        result = gtpyhop.find_plan(state, [(spec.name, *args)])
    if result is False or result is None:  # find_plan's two ways of saying "no plan"
        return None
    return [PlanStep(step[0], tuple(step[1:])) for step in result]


def _explain_failure(spec: TaskSpec, facts: dict[str, bool], args: tuple[str, ...]) -> str:
    helpful = []
    for f in spec.fact_names:
        flipped = {**facts, f: not facts[f]}
        if not _inconsistencies(spec, flipped) and _find_plan(spec, flipped, args) is not None:
            helpful.append(f"{f}={not facts[f]}")
    hint = f"; it would be possible with {' or '.join(helpful)}" if helpful else ""
    return f"no plan for {spec.name}{args!r} from {_show(facts)}{hint}"


# --- public API ----------------------------------------------------------


def task_domain(task: str, domain: str | None = None) -> str:
    """``domain``, or the one ``task`` runs in when none is named."""
    return domain or _task(task).default_domain or DEFAULT_DOMAIN


def task_names() -> list[str]:
    return sorted(TASKS)


def task_facts(task: str) -> tuple[str, ...]:
    """The fact names the abstraction must provide for ``task``."""
    return _task(task).fact_names


def goal_reached(task: str, facts: Mapping[str, bool]) -> bool:
    spec = _task(task)
    facts = _facts(spec, facts)
    return all(facts[f] == v for f, v in spec.goal)


def plan(task: str, facts: Mapping[str, bool], args: tuple[str, ...] | None = None) -> list[PlanStep]:
    """The options that accomplish ``task`` from the symbolic state ``facts``.

    Returns ``[]`` iff the task is already accomplished; raises
    :class:`RetreadError` for an unknown task, missing facts, inconsistent
    facts, or a state from which the task cannot be accomplished.
    """
    spec = _task(task)
    args = _args(spec, args)
    facts = _facts(spec, facts)
    _check_consistent(spec, facts)
    steps = _find_plan(spec, facts, args)
    if steps is None:
        raise RetreadError(_explain_failure(spec, facts, args))
    final = simulate_plan(task, facts, steps, args)[-1] if steps else facts
    if not all(final[f] == v for f, v in spec.goal):  # would be a domain bug
        raise RetreadError(f"plan {[str(s) for s in steps]} for {spec.name} does not reach its goal")
    return steps


def option_effects(task: str) -> dict[str, dict[str, bool]]:
    """Each option's TERM facts for ``task``, e.g. ``{"reach": {"near": True}, ...}``."""
    spec = _task(task)
    return {o: _flat_literals(spec, o, "eff") for o in spec.options}


def option_preconditions(task: str) -> dict[str, dict[str, bool]]:
    """Each option's INIT facts for ``task``, e.g. ``{"grasp": {"near": True}, ...}``."""
    spec = _task(task)
    return {o: _flat_literals(spec, o, "pre") for o in spec.options}


def simulate_plan(task: str, facts: Mapping[str, bool], steps: Iterable[PlanStep],
                  args: tuple[str, ...] | None = None) -> list[dict[str, bool]]:
    """The symbolic states after each of ``steps`` (one dict per step).

    Raises :class:`RetreadError` if a step is not an option of ``task``, is
    called with other objects than the task's, or its INIT facts do not hold.
    """
    spec = _task(task)
    args = _args(spec, args)
    facts = _facts(spec, facts)
    state = _to_state(spec, facts, args)
    out = []
    for i, step in enumerate(steps):
        if step.option not in spec.options:
            raise did_you_mean(f"option of {spec.name}", step.option, spec.options)
        expected = _grounded(spec, step.option, args)
        if tuple(step.args) != expected:
            raise RetreadError(
                f"step {i} {step}: in {spec.name}{args!r} {step.option} is called with {expected!r}"
            )
        before = _from_state(spec, state, args)
        new = _ACTIONS[step.option](state.copy(), *step.args)
        if new is False or new is None:
            pre = option_preconditions(task)[step.option]
            unmet = [f"{f}={v}" for f, v in pre.items() if before[f] != v]
            raise RetreadError(
                f"step {i} {step} is not applicable in {_show(before)}: INIT needs {', '.join(unmet)}"
            )
        state = new
        out.append(_from_state(spec, state, args))
    return out


def _all_states(task: str) -> Iterable[dict[str, bool]]:
    """Every assignment of the task's facts (for tests and diagnostics)."""
    names = task_facts(task)
    for values in itertools.product((False, True), repeat=len(names)):
        yield dict(zip(names, values))

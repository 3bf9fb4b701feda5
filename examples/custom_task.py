"""A task retread does not ship, made of the options it has: bring the cup over the target and hold it there.

    .venv/bin/python examples/custom_task.py                          # kinematic domain, two worker processes
    .venv/bin/python examples/custom_task.py --domain kinova3 --episodes 50

1. declare the task: the facts it reads, the options it calls, its goal and its HTN methods;
2. register it: the planner, predict, plan_and_execute and their worker processes know it from then on;
3. plan it and predict its success from the zoo's recorded sets, without running anything;
4. repair the pairs the oracle calls not composable and execute the plan on two worker processes.

(Not "put the cup back where it was": no option sets the cup down anywhere but on the target, and no fact
says where it started; a new option and a new fact make a new domain, as in tests/toy_domain.py.)
"""

import argparse

import retread
from retread.planning.htn import BRING_ABOVE


# 1. The task's symbolic state is facts the domain already reports after every option (near, holding, lifted,
#    above_target), each read from a state variable over the task's objects. Its HTN methods say how to reach the
#    goal: the task is done when the cup is held above the target, else bring it there; BRING_ABOVE holds the
#    built-in methods for the sub-goals (reach, grasp, lift, carry, each only if not achieved yet). Methods are
#    top-level functions, so the worker processes can be given them.
def m_already_held_over(state, item, target):
    return [] if state.holding[item] and state.above[(item, target)] else False


def m_hold_over(state, item, target):
    return [("achieve_above", item, target)]


HOLD_OVER = retread.TaskSpec(
    name="hold_over",
    params=("item", "target"),
    default_args=("cup", "target"),
    facts=(  # (fact as the domain reports it, state variable, task roles it is about)
        ("near", "near", ("item",)),
        ("holding", "holding", ("item",)),
        ("lifted", "lifted", ("item",)),
        ("above_target", "above", ("item", "target")),
    ),
    option_roles=(("reach", ("item",)), ("grasp", ("item",)), ("lift", ("item",)), ("carry", ("item", "target"))),
    goal=(("holding", True), ("above_target", True)),
    methods=(("hold_over", (m_already_held_over, m_hold_over)), *BRING_ABOVE),
)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", default="kinematic", help="kinematic (fast numpy) or kinova3 (MuJoCo)")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()

    # 2. Register it. Done here, under the __main__ guard, it still reaches the worker processes: the pool hands
    #    each of them the registrations this process made.
    retread.register_task(HOLD_OVER)

    # 3. Plan and predict: GTPyhop's plan, and the oracle's verdict on each adjacent pair of options.
    prediction = retread.predict("hold_over", args.domain)
    print("plan:", " → ".join(str(step) for step in prediction.plan))
    for pair in prediction.pairs:
        print(f"  {pair.upstream:>5} → {pair.downstream:<5} predicted {pair.predicted_success:6.1%}  {pair.verdict}")
    print(f"predicted task success {prediction.sequence.success:.1%}")

    # 4. Repair (adaptations the zoo holds cost nothing) and execute, episode e with seed e on any worker.
    report = retread.plan_and_execute("hold_over", args.domain, episodes=args.episodes, workers=args.workers)
    for reason in report.repair.reasons:
        print("repair", reason)
    for step, predicted, measured in zip(report.prediction.plan, report.prediction.sequence.prefix_success,
                                         report.first_pass_prefix()):
        print(f"  after {str(step):<20} predicted {predicted:6.1%}  measured {measured['rate']:6.1%} (n={measured['n']})")
    success = report.success
    print(f"task success {success['rate']:.1%} [{success['low']:.1%}, {success['high']:.1%}] over {success['n']} episodes")

"""Predict, repair and execute pick_place on the kinematic domain, top to bottom.

    .venv/bin/python examples/predict_and_repair.py

1. plan the task with GTPyhop;
2. ask the oracle, without running anything, which adjacent options compose;
3. measure what the independent options really do as a pair;
4. repair the plan as `auto` does: the repairs that raise the predicted task success most (the shipped zoo has them);
5. measure the worst pair again, with its repair in place.
"""

from retread.adaptation.adapters import measure_pair
from retread.adaptation.library import Library
from retread.adaptation.selection import repair_plan
from retread.planning.predict import predict

DOMAIN = "kinematic"
EPISODES = 200

# 1-2. plan and predict: no simulator is built here
prediction = predict("pick_place", DOMAIN)
print("plan:", " -> ".join(str(step) for step in prediction.plan))
for pair in prediction.pairs:
    estimates = ", ".join(f"{name} {e.predicted_success:.0%}" for name, e in pair.estimates.items())
    print(f"  {pair.upstream:>5} -> {pair.downstream:<5} {pair.verdict:>14}   ({estimates})")
print(f"predicted sequence success: {prediction.sequence.success:.1%} "
      f"[{prediction.sequence.low:.1%}, {prediction.sequence.high:.1%}]")

# 3. measure the pair the oracle likes least
library = Library.of(DOMAIN)
worst = min(prediction.pairs, key=lambda p: p.predicted_success)
before = measure_pair(library, (worst.upstream, None), (worst.downstream, None), EPISODES, seed=1)
print(f"\n{worst.upstream} -> {worst.downstream}: predicted {worst.predicted_success:.0%}, measured {before['rate']:.0%}")

# 4. repair the plan from the zoo: weakest link first, each decision with its reason
fixed = repair_plan(library, prediction.pairs, target=0.9, train=False, measure_episodes=0)
for reason in fixed.reasons:
    print("repair:", reason)
adaptation = next(a for a in fixed.adaptations if (a.upstream, a.downstream) == (worst.upstream, worst.downstream))
print(f"{adaptation.method}: retrained {adaptation.retrained}, {adaptation.samples} samples, cached={adaptation.cached}")

# 5. measure the repaired pair, with the retrained option in its place
after = measure_pair(library, *adaptation.pair_options(), EPISODES, seed=1)
print(f"after repair: measured {after['rate']:.0%} [{after['low']:.0%}, {after['high']:.0%}]")

"""Experiments: the layer that runs the whole system and measures it, above planning.

It is named for what its modules do with the layers below: each one runs the plan's options in the simulator
over many seeded episodes and reports what it measured. ``run`` plans, predicts, repairs and executes a task
(:func:`~retread.experiments.run.plan_and_execute`); ``evaluation`` is the paper's protocol with its resumable
ledger; ``calibration`` runs held-out chains to check the oracle's predictions; ``figures`` draws what they
measured; ``pool`` is the process pool they run workers on. ``planning`` below stays the planner, predict-only
and the executor of one episode; only this layer and the CLI above it import from here.
"""

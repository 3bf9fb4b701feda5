# SAC for the pointer domain of tests/toy_domain.py; tests/tiny.py shrinks the evaluation and the sets further.
default:
  algo: SAC
  total_steps: 3000
  seed: 0
  algo_kwargs:
    learning_rate: 0.003
    gamma: 0.9

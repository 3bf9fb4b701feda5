# SB3 hyperparameters for the kinematic domain, one block per option (rl-baselines3-zoo style).
# `default` applies to every option; an option's block overrides it key by key.
default:
  algo: SAC
  total_steps: 150000
  seed: 0
  eval_every: 4000
  eval_episodes: 50
  confirm_episodes: 200
  success_threshold: 0.95
  checkpoint_every: 10000
  result_episodes: 1000
  probe_episodes: 1000
  torch_threads: 1
  algo_kwargs:
    learning_rate: 0.001
    buffer_size: 200000
    batch_size: 256
    learning_starts: 1000
    gamma: 0.95
    train_freq: 1
    gradient_steps: 1
  finetune_kwargs:  # warm starts (origin-finetune): act with the policy from step one, learn gently
    learning_starts: 0
    learning_rate: 0.0001
  policy_kwargs:
    net_arch: [128, 128]

reach: {}
grasp: {}
lift: {}
carry: {}
place: {}

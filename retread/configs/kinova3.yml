# SB3 hyperparameters for the robosuite Kinova3 domain, one block per option (rl-baselines3-zoo style).
# ~120-145 env steps/s per core; SAC with one update per step runs ~50 steps/s alone, ~33 with two runs in
# parallel, so budgets are hours. The paper's algorithm and network size.
default:
  algo: SAC
  total_steps: 300000
  seed: 0
  eval_every: 10000
  eval_episodes: 30
  confirm_episodes: 200
  success_threshold: 0.95
  checkpoint_every: 10000
  result_episodes: 1000
  probe_episodes: 500
  torch_threads: 1
  algo_kwargs:
    learning_rate: 0.0003
    buffer_size: 300000
    batch_size: 256
    learning_starts: 5000
    gamma: 0.97
    train_freq: 1
    gradient_steps: 1
  finetune_kwargs:  # warm starts (origin-finetune): act with the policy from step one, learn gently
    learning_starts: 0
    learning_rate: 0.0001
  policy_kwargs:
    net_arch: [256, 256]

reach:
  finetune_kwargs:
    critic_warmup: 5000
grasp: {}
lift: {}
carry:
  probe_episodes: 1000  # half of them where lift hands over (staging.carry_probe)
place:
  probe_episodes: 2000  # a-priori AUROC on carry's real ends (dev seeds): 0.80 with 2000, 0.78 with 4000

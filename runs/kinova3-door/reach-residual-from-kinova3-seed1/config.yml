algo: SAC
algo_kwargs:
  batch_size: 256
  buffer_size: 300000
  gamma: 0.97
  gradient_steps: 1
  learning_rate: 0.0003
  learning_starts: 5000
  train_freq: 1
broad_start_fraction: 0.5
checkpoint_every: 10000
confirm_episodes: 200
eval_episodes: 30
eval_every: 10000
failure_penalty: 0.0
finetune_kwargs:
  learning_rate: 0.0001
  learning_starts: 10000
n_envs: 1
policy_kwargs:
  net_arch:
  - 256
  - 256
probe_episodes: 500
residual_kwargs:
  ent_coef: auto_0.01
  initial_log_std: -2.0
  learning_starts: 1000
result_episodes: 1000
reward_scale: 1.0
seed: 1
success_threshold: 0.95
torch_threads: 1
total_steps: 300000

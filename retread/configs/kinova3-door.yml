# SB3 hyperparameters for the Kinova3 door domain, one block per option (rl-baselines3-zoo style). The cup
# scene's settings (kinova3.yml): same arm, controller, observation layout and reward form, and the door scene
# steps about as fast. Rewards, horizons and TERM are the options' own (retread/domains/kinova3/door_options.py):
# -tanh(2 d)^2 per step, 10 per metre of progress (30 for turn and pull, whose distances are arcs of a few cm),
# +1000 at TERM.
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
  # --residual (the cup's reach corrected through the door's view): after 1 000 uniform random steps the correction
  # starts at zero with noise of std ~0.14 and entropy weight 0.01. With SAC's own start (5 000 random steps, then a
  # correction of std ~1 and entropy weight 1) the door reach converged in 90k and 50k steps on training seeds 0 and
  # 1; with these, docs/results.md (residual reuse)
  residual_kwargs:
    learning_starts: 1000
    ent_coef: auto_0.01
    initial_log_std: -2.0
  policy_kwargs:
    net_arch: [256, 256]

# from scratch, for the handle (the reuse baseline: the cup's reach and grasp load here as they are)
reach:
  # from home the hand is ~50 cm from the lever and must turn ~90 deg from the cup's top-down approach: from home
  # alone both the reused and the fresh run stayed at 0 % (40k and 30k steps); half the episodes start on the way
  # to the lever (reach_probe), judged from home alone
  broad_start_fraction: 0.5
  # --reuse kinova3: updating from the first step (learning_starts 0) wrecked the cup's reach here -- its critic
  # knows the cup's reward, and 20k steps later the hand ended ~1 m from the lever (eval 0 % at 10k and 20k);
  # the cup's policy first fills the buffer with approaches to the lever, then learning starts
  finetune_kwargs:
    learning_starts: 10000
grasp: {}
# scripted OSC: turn 48-51 steps of its 100, pull 15-19 of 100 (scripts/door_scripted.py); one DOF each, dense
# arc shaping: budgeted like the cup's lift and carry, which converged in 10k and 40k steps
turn:
  total_steps: 100000
  eval_every: 5000
pull:
  total_steps: 100000
  eval_every: 5000

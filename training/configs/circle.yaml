# Scenario "circle": 6 e-puck robots learn to track the built-in circle (radius 0.5 m).
# The policy drives the motion (v, omega); the reference policy's admission protocol sends the
# messages. `python -m training.train --config circle --algo ppo`
scenario: circle

env:                      # curve_env.config.EnvConfig keys
  curves: [circle]
  n_robots: 6
  max_cycles: 600         # 30 s training episodes at 20 Hz
  actuation: unicycle
  reward:                 # per-step weights; approach = 10 x distance so the penalty per metre
    distance: 1.0         # does not jump when a robot is admitted (distance term is |d| / 0.1 m)
    approach: 10.0
    spacing: 2.0
    speed: 1.0
    collision: 5.0
    message: 0.0          # messages come from the reference protocol, not from the policy

adapter:                  # training.vec_env.AdapterOptions
  obs_mode: motion
  comms: reference
  learn_comms: false
  residual: false

train:                    # training.train.Args fields
  n_envs: 2
  total_timesteps: 4000000
  checkpoint_minutes: 3
  eval_every: 200000
  eval_episodes: 1
  eval_seconds: 40
  eval_settle: 20

ppo:                      # stable_baselines3.PPO keyword arguments
  n_steps: 512            # x 12 robot slots = 6144 samples per update
  batch_size: 512
  n_epochs: 5
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [128, 128]
    log_std_init: -1.0

sac:                      # stable_baselines3.SAC keyword arguments
  learning_rate: 0.0003
  buffer_size: 300000
  batch_size: 256
  learning_starts: 5000
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  policy_kwargs:
    net_arch: [128, 128]

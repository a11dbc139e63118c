# Scenario "mixed_curves": two curves at once (ellipse and peanut), 8 robots choose between
# them through the reference admission protocol; the policy learns the motion.
scenario: mixed_curves

env:
  curves: [ellipse, peanut]
  n_robots: 8
  max_cycles: 800
  reward: {distance: 1.0, approach: 10.0, spacing: 2.0, speed: 1.0, collision: 5.0, message: 0.0}

adapter:
  obs_mode: motion
  comms: reference

train:
  n_envs: 1
  total_timesteps: 4000000
  checkpoint_minutes: 3
  eval_every: 200000
  eval_seconds: 60
  eval_settle: 30

ppo:
  n_steps: 512
  batch_size: 512
  n_epochs: 5
  learning_rate: 0.0003
  gamma: 0.99
  policy_kwargs: {net_arch: [128, 128], log_std_init: -1.0}

sac:
  learning_rate: 0.0003
  buffer_size: 300000
  batch_size: 256
  learning_starts: 5000
  policy_kwargs: {net_arch: [128, 128]}

# Scenario "circle_schedule": the circle with robots joining and leaving mid-episode.
# 4 robots at reset, 3 join at 8 s, 2 random robots leave at 18 s, 1 more joins at 22 s;
# 8 robot slots per env copy (names are never reused). Same reward and adapter as circle.yaml.
scenario: circle_schedule

env:
  curves: [circle]
  n_robots: 4
  max_cycles: 600
  schedule:
    - {t: 8.0, add: 3}
    - {t: 18.0, remove: 2}
    - {t: 22.0, add: 1}
  reward: {distance: 1.0, approach: 10.0, spacing: 2.0, speed: 1.0, collision: 5.0, message: 0.0}

adapter:
  obs_mode: motion
  comms: reference
  leave_as_truncation: true   # a robot taken away did nothing wrong: bootstrap its last step

train:
  n_envs: 2
  total_timesteps: 4000000
  checkpoint_minutes: 3
  eval_every: 200000
  eval_seconds: 40
  eval_settle: 20

ppo:
  n_steps: 512
  batch_size: 512
  n_epochs: 5
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  policy_kwargs: {net_arch: [128, 128], log_std_init: -1.0}

sac:
  learning_rate: 0.0003
  buffer_size: 300000
  batch_size: 256
  learning_starts: 5000
  policy_kwargs: {net_arch: [128, 128]}

vehicle:
  length_m: 5.0
  max_wheel_angle_deg: 35.0
  max_accel: 3.0
  max_decel: 6.0
  speed_gain: 1.5
  max_speed: 30.0
camera:
  width: 256
  height: 144
  hfov_deg: 90.0
  mount_height_m: 1.5
  pitch_deg: 8.0
  side_yaw_deg: 3.0
  texture_resolution_m: 0.1
  roi_top: 2
  roi_height: 59
  roi_width: 255
expert:
  l_ref: 1.0
  k_steering: 5.0
  v_cruise: 13.8
  k_speed: 10.0
  v_min: 3.0
  k_lateral: 0.02
  k_heading: 0.25
  heading_feedback: course
labels:
  tau_safe: 0.5
  tau_turn_deg: 0.25
  tau_speed_turn: 10.0
  tau_speed_straight: 13.75
  steering_deg_at_tau_safe: 0.25
  speed_at_tau_safe: 1.0
env:
  dt: 0.1
  substeps: 2
  max_seconds: 1000.0
  speed_history: 10
  cameras:
  - front
  start_speed: 8.0
  start_lateral_jitter_m: 0.5
  start_heading_jitter_deg: 3.0
data:
  d0_samples: 2800
  cameras:
  - front
  p_speed: 4.0
  side_steering_offset_deg: 0.75
  side_camera_labels: eq3cam
  record_every: 3
  episode_steps: 300
  steering_noise: 0.0
  speed_noise: 0.0
  noise_rho: 0.95
  start_speed_min: 0.0
  start_speed_max: 14.0
model:
  conv_channels:
  - 12
  - 24
  - 32
  - 32
  conv_kernels:
  - - 7
    - 11
  - - 5
    - 5
  - - 3
    - 3
  - - 3
    - 3
  conv_strides:
  - - 2
    - 4
  - - 2
    - 2
  - - 2
    - 2
  - - 1
    - 1
  visual_fc:
  - 64
  - 32
  lstm_hidden: 16
  speed_fc:
  - 16
  head_fc: 32
  wheel_angle_input: false
train:
  lr: 0.002
  beta1: 0.9
  beta2: 0.999
  batch_size: 32
  epochs: 30
  last_batch: merge
  brightness: 0.4
  class_holdout: 0.2
  holdout_block: 60
  class_epochs: 20
  class_lr: 0.001
  device: cpu
  device_name: null
  threads: 1
  precision: fp32
  member_workers: 1
eval:
  samples: 10000
  cars: 16
loop:
  algo: oracle
  iterations: 10
  queries_per_iteration: 320
  validation_samples: 1000
  test_tracks:
  - test1
  - test2
  - test3
  stress_tracks:
  - stress_tight
  - stress_narrow
  - stress_chicane
  - stress_clockwise
  - stress_mix
  stress_samples: 8000
  select: validation
  warm_start: false
  retrain_epochs: 3
  max_rollout_steps: 32000
  rollout_cars: 4
  protocol: budget
  query_rate: 0.1
  calibration_steps: 1000
  query_cameras:
  - front
algo:
  members: 1
  bootstrap: false
experiment: paper
logger: none
seed: 1
protocol_version: 4

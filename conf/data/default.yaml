# Expert datasets (src/sdagger_cli/data/collect.py). A sample is one ROI image and its label.
d0_samples: 2800              # the paper's D0: 2800 images (section Training)
# Every recorded state gives one sample per camera. [front, left, right] is the paper's three-camera
# set-up with Eq. 3cam labels; it is not the default: its mean l2 measured 3.5-7x front-only's
# (seeds 0-2), from the p_speed speed offset, not the steering (README, "Cameras").
cameras: [front]
p_speed: 4.0                  # m/s taken off the speed label of the side cameras (Eq. 3cam)
# Eq. 3cam's steering offset (the paper's gamma): left label = front - offset, right = front + offset
# (alpha units, degrees). The expert's answer to a view yawed by camera.side_yaw_deg (3 deg) is
# expert.k_heading x 3 deg = 0.75 deg; the camera angle itself (3.0) is 4x that, a curvature of
# 0.052 1/m. A plain number: update it by hand with k_heading or side_yaw_deg (tests check it).
side_steering_offset_deg: 0.75
side_camera_labels: eq3cam    # eq3cam: the paper's rule; expert: the expert's action at the yawed pose
record_every: 3               # record one state every this many env steps (decorrelates, covers >2 laps)
episode_steps: 300            # expert rollouts restart at a random pose after this many steps
# Perturbations (ours): the car executes expert + AR(1) noise; labels stay the clean expert action.
steering_noise: 0.01          # rad (alpha units), stationary std of the steering perturbation
speed_noise: 3.0              # m/s, stationary std of the speed perturbation (breaks "label = current speed")
noise_rho: 0.95               # AR(1) coefficient per step (correlation time ~2 s)
start_speed_min: 0.0          # rollout start speed drawn uniformly in [min, max]; low starts teach acceleration
start_speed_max: 14.0

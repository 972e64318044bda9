# Table "Threshold Values in Labeling Process".
tau_safe: 0.5
tau_turn_deg: 0.25
tau_speed_turn: 10.0
tau_speed_straight: 13.75
# Scale of the l2 metric. The paper: tau_safe = 0.5 "yields 0.25 deg for the steering angle and
# 1 m/s for the speed difference", so each action error is scaled to make that hold (labels.py).
steering_deg_at_tau_safe: 0.25
speed_at_tau_safe: 1.0

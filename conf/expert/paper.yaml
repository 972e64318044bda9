# The paper's expert (section Expert Policy): l_ref = 1 m, k_steering = 5, V_cruise = 13.8 m/s, k_speed = 10.
l_ref: 1.0
k_steering: 5.0
v_cruise: 13.8
k_speed: 10.0
v_min: 3.0          # floor on the speed command, so a sharp turn never asks to stop
# Our addition: the smallest feedback that keeps the car on the road (README, "The expert").
k_lateral: 0.02     # rad of steering per metre of lateral offset
k_heading: 0.25     # rad of steering per rad of heading error
heading_feedback: course  # the heading k_heading corrects: course (direction of travel, holds the slip) or body (named variant)

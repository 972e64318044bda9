# highway-env kinematic bicycle (Vehicle.LENGTH is its wheelbase model) and our speed controller.
length_m: 5.0
max_wheel_angle_deg: 35.0   # sets the minimum turning radius that track validation enforces
max_accel: 3.0              # m/s^2, speed controller limits
max_decel: 6.0
speed_gain: 1.5             # 1/s, acceleration = gain * (target speed - speed), clipped
max_speed: 30.0

dt: 0.1                       # seconds per env step (policy frequency 10 Hz)
substeps: 2                   # highway-env Vehicle.step calls per env step
max_seconds: 1000.0           # truncation
speed_history: 10             # length of the past speed profile in the observation
cameras: [front]              # any of front, left, right; [] for no rendering
start_speed: 8.0
start_lateral_jitter_m: 0.5   # reset() draws the start pose around the centreline
start_heading_jitter_deg: 3.0

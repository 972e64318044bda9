name: stress_narrow
description: "Stress (beyond the paper), anticlockwise: the training track's kind of turns (30-120 m, both ways) on a 4.5 m road instead of 7 m, so the same lateral error leaves the road sooner."
width: 4.5
start: {x: 0.0, y: 0.0, heading_deg: 0.0}
segments:
  - straight: 150.0
  - left: {radius: 40, angle_deg: 90}
  - straight: 50.0
  - right: {radius: 35, angle_deg: 60}
  - straight: 73.114
  - left: {radius: 30, angle_deg: 150}
  - straight: 64.515
  - left: {radius: 120, angle_deg: 45}
  - straight: 40.0
  - right: {radius: 50, angle_deg: 75}
  - straight: 35.0
  - left: {radius: 45, angle_deg: 120}
  - straight: 40.0
  - left: {radius: 80, angle_deg: 90}

name: stress_chicane
description: "Stress (beyond the paper), anticlockwise: four chicanes and S-bends of 15-25 m radius that swap direction with 0-10 m between them, joined by 25-40 m corners."
width: 7.0
start: {x: 0.0, y: 0.0, heading_deg: 0.0}
segments:
  - straight: 40.0
  - left: {radius: 20, angle_deg: 45}
  - right: {radius: 20, angle_deg: 90}
  - straight: 5.0
  - left: {radius: 20, angle_deg: 45}
  - straight: 30.0
  - left: {radius: 25, angle_deg: 90}
  - straight: 8.0
  - right: {radius: 18, angle_deg: 90}
  - left: {radius: 18, angle_deg: 90}
  - straight: 5.0
  - right: {radius: 18, angle_deg: 45}
  - left: {radius: 15, angle_deg: 45}
  - straight: 30.0
  - left: {radius: 30, angle_deg: 90}
  - straight: 10.0
  - right: {radius: 22, angle_deg: 60}
  - straight: 5.0
  - left: {radius: 22, angle_deg: 120}
  - straight: 6.0
  - right: {radius: 16, angle_deg: 60}
  - straight: 104.611
  - left: {radius: 25, angle_deg: 90}
  - straight: 8.0
  - right: {radius: 25, angle_deg: 45}
  - left: {radius: 25, angle_deg: 45}
  - straight: 47.578
  - left: {radius: 40, angle_deg: 90}
  - straight: 20.0

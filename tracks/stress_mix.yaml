name: stress_mix
description: "Stress (beyond the paper), clockwise on a 5.5 m road: a 15-20 m chicane, a 180 deg right-hander of 35 m, a 14 m S-bend, 12 and 25 m corners and a quick kink."
width: 5.5
start: {x: 0.0, y: 0.0, heading_deg: 0.0}
segments:
  - straight: 100.0
  - left: {radius: 20, angle_deg: 45}
  - right: {radius: 15, angle_deg: 90}
  - left: {radius: 20, angle_deg: 45}
  - straight: 40.0
  - right: {radius: 35, angle_deg: 180}
  - straight: 80.0
  - left: {radius: 14, angle_deg: 90}
  - straight: 27.991
  - right: {radius: 14, angle_deg: 90}
  - straight: 118.577
  - right: {radius: 12, angle_deg: 90}
  - straight: 30.0
  - right: {radius: 18, angle_deg: 45}
  - straight: 5.0
  - left: {radius: 18, angle_deg: 45}
  - straight: 30.0
  - right: {radius: 25, angle_deg: 90}
  - straight: 10.0

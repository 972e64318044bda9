name: train
description: "Training circuit (anticlockwise): sharp and gentle left and right turns and a long straight, so all six unsafe trajectory kinds occur."
width: 7.0
start: {x: 0.0, y: 0.0, heading_deg: 0.0}
segments:
  - straight: 120.0
  - left: {radius: 40, angle_deg: 90}
  - straight: 40.0
  - left: {radius: 220, angle_deg: 45}
  - straight: 30.0
  - right: {radius: 30, angle_deg: 90}
  - straight: 30.0
  - left: {radius: 25, angle_deg: 135}
  - straight: 50.0
  - right: {radius: 200, angle_deg: 45}
  - straight: 60.0
  - left: {radius: 60, angle_deg: 90}
  - straight: 63.751
  - right: {radius: 35, angle_deg: 60}
  - straight: 30.0
  - left: {radius: 45, angle_deg: 150}
  - straight: 434.577
  - left: {radius: 120, angle_deg: 45}

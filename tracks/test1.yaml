name: test1
description: "Unseen test circuit 1 (anticlockwise): wide sweepers of 80-150 m, a 35 m hairpin and one right-hander."
width: 7.0
start: {x: 0.0, y: 0.0, heading_deg: 0.0}
segments:
  - straight: 82.894
  - left: {radius: 80, angle_deg: 90}
  - straight: 65.538
  - left: {radius: 35, angle_deg: 90}
  - straight: 60.0
  - right: {radius: 120, angle_deg: 60}
  - straight: 60.0
  - left: {radius: 45, angle_deg: 150}
  - straight: 120.0
  - left: {radius: 150, angle_deg: 90}

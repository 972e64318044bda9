name: stress_clockwise
description: "Stress (beyond the paper), clockwise: a dog-bone of two 270 deg right-hand loops (32 and 20 m, tighter than any right-hander of the training track) joined by straights, with 20-25 m left kinks at the necks and a 30 m S-bend; the training track turns mostly left."
width: 7.0
start: {x: 0.0, y: 0.0, heading_deg: 0.0}
segments:
  - straight: 175.499
  - left: {radius: 25, angle_deg: 45}
  - straight: 5.0
  - right: {radius: 32, angle_deg: 270}
  - straight: 5.0
  - left: {radius: 25, angle_deg: 45}
  - straight: 100.0
  - right: {radius: 30, angle_deg: 30}
  - straight: 6.349
  - left: {radius: 30, angle_deg: 30}
  - straight: 100.0
  - left: {radius: 20, angle_deg: 45}
  - straight: 3.0
  - right: {radius: 20, angle_deg: 270}
  - straight: 3.0
  - left: {radius: 20, angle_deg: 45}
  - straight: 60.0

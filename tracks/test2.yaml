name: test2
description: "Unseen test circuit 2 (anticlockwise): a left-right-left chicane of 30 m radius, then a right-left S-bend."
width: 7.0
start: {x: 0.0, y: 0.0, heading_deg: 0.0}
segments:
  - straight: 131.547
  - left: {radius: 30, angle_deg: 60}
  - straight: 20.0
  - right: {radius: 30, angle_deg: 60}
  - straight: 20.0
  - left: {radius: 30, angle_deg: 60}
  - straight: 40.0
  - left: {radius: 50, angle_deg: 120}
  - straight: 120.0
  - right: {radius: 40, angle_deg: 60}
  - straight: 20.0
  - left: {radius: 40, angle_deg: 60}
  - straight: 80.0
  - left: {radius: 70, angle_deg: 120}
  - straight: 91.547
  - left: {radius: 90, angle_deg: 60}

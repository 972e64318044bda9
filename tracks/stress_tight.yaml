name: stress_tight
description: "Stress (beyond the paper), anticlockwise: a mountain-road switchback of 10 and 12 m hairpins, 90 deg corners of 10-18 m and a 14 m S-bend, all tighter than the training track's 25 m minimum, most entered from straights at cruise speed."
width: 7.0
start: {x: 0.0, y: 0.0, heading_deg: 0.0}
segments:
  - straight: 120.0
  - left: {radius: 12, angle_deg: 90}
  - straight: 80.0
  - left: {radius: 10, angle_deg: 180}
  - straight: 40.0
  - right: {radius: 12, angle_deg: 180}
  - straight: 80.0
  - left: {radius: 15, angle_deg: 90}
  - straight: 60.0
  - left: {radius: 10, angle_deg: 90}
  - straight: 41.0
  - right: {radius: 14, angle_deg: 90}
  - straight: 20.0
  - left: {radius: 14, angle_deg: 90}
  - straight: 50.0
  - left: {radius: 18, angle_deg: 90}
  - straight: 27.0

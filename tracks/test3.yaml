name: test3
description: "Unseen test circuit 3 (clockwise): mostly right turns, a 28 m hairpin and one left kink."
width: 7.0
start: {x: 0.0, y: 0.0, heading_deg: 0.0}
segments:
  - straight: 200.0
  - right: {radius: 45, angle_deg: 90}
  - straight: 43.157
  - right: {radius: 100, angle_deg: 60}
  - straight: 46.208
  - left: {radius: 35, angle_deg: 90}
  - straight: 60.0
  - right: {radius: 28, angle_deg: 150}
  - straight: 120.0
  - right: {radius: 180, angle_deg: 60}
  - straight: 60.0
  - right: {radius: 60, angle_deg: 90}

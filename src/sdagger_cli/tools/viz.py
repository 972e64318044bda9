"""Pictures: the track map coloured by maneuver class, and video frames of the car driving."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from sdagger_cli.labels import UNSAFE_CLASS_NAMES
from sdagger_cli.sim.env import TrackEnv
from sdagger_cli.sim.expert import Expert
from sdagger_cli.sim.fleet import Fleet

CLASS_COLORS = {
    "LL": "#1f77b4", "HL": "#17becf", "LR": "#d62728", "HR": "#ff9896",
    "LS": "#7f7f7f", "HS": "#2ca02c",
}


class TrackMap:
    """A top-down picture of the whole track (the camera texture, shrunk) with a car marker."""

    def __init__(self, env: TrackEnv, size: int):
        if env.rig is None:
            from sdagger_cli.sim.camera import CameraRig

            env.rig = CameraRig(env.track, env.cfg.camera)
        texture = env.rig.texture
        self.scale = size / max(texture.shape[:2])
        rows, cols = texture.shape[:2]
        shape = (max(1, round(cols * self.scale)), max(1, round(rows * self.scale)))
        small = cv2.resize(texture, shape, interpolation=cv2.INTER_AREA)
        self.image = np.full((size, size, 3), 40, np.uint8)
        self.offset = ((size - small.shape[0]) // 2, (size - small.shape[1]) // 2)
        self.image[
            self.offset[0] : self.offset[0] + small.shape[0],
            self.offset[1] : self.offset[1] + small.shape[1],
        ] = small
        self.world_to_texture = env.rig.world_to_texture

    def to_pixel(self, x: float, y: float) -> tuple[int, int]:
        col, row = self.world_to_texture @ np.array([x, y, 1.0])
        return int(col * self.scale + self.offset[1]), int(row * self.scale + self.offset[0])

    def draw_car(self, x: float, y: float, heading: float) -> np.ndarray:
        image = self.image.copy()
        u, v = self.to_pixel(x, y)
        tip = (int(u + 9 * math.cos(heading)), int(v - 9 * math.sin(heading)))
        cv2.circle(image, (u, v), 5, (255, 40, 40), -1, cv2.LINE_AA)
        cv2.line(image, (u, v), tip, (255, 255, 255), 2, cv2.LINE_AA)
        return image


def compose_video_frame(env: TrackEnv, track_map: TrackMap, action, offroad_events: int):
    """Front camera (2x) beside the map, with speed, steering and lap written on it."""
    camera = cv2.resize(env.render_camera("front"), (512, 288), interpolation=cv2.INTER_LINEAR)
    state = env.state
    map_image = track_map.draw_car(state.x, state.y, state.heading)
    frame = np.hstack([camera, map_image])
    lines = (
        f"{env.track.name}  t={env.time:.1f} s  lap {env.laps}  off-road {offroad_events}",
        f"speed {state.speed:5.2f} m/s  steering {math.degrees(float(action[0])):+5.2f} deg",
    )
    for row, text in enumerate(lines):
        origin = (10, 22 + 22 * row)
        cv2.putText(frame, text, origin, cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(frame, text, origin, cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1,
                    cv2.LINE_AA)
    return frame


def expert_lap(env: TrackEnv) -> tuple[np.ndarray, np.ndarray]:
    """One lap of the expert from s = 0 on the centreline: positions (N, 2) and classes (N,)."""
    expert = Expert(env.track, env.cfg.expert)
    env.reset(seed=0)
    env.place(0.0, 0.0, 0.0, env.cfg.expert.v_cruise)
    fleet = Fleet([env], restart_off_road=False)
    positions, classes = [], []
    while env.progress < env.track.length:
        action, maneuver = expert.act_and_maneuver(env.state, env.cfg.labels)
        positions.append((env.state.x, env.state.y))
        classes.append(maneuver)
        fleet.step(0, np.asarray(action, np.float32))
    return np.array(positions), np.array(classes, np.int64)


def save_track_figure(env: TrackEnv, out: Path) -> dict[str, int]:
    """The map coloured by maneuver class (the road's, labels.maneuver_class) along an expert
    lap, and a camera strip.

    Returns the number of lap samples per class.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sdagger_cli.io import atomic_write

    positions, classes = expert_lap(env)
    fig = plt.figure(figsize=(9, 9.5), constrained_layout=True)
    grid = fig.add_gridspec(2, 3, height_ratios=[4, 1])
    ax = fig.add_subplot(grid[0, :])
    counts = {}
    for index, name in enumerate(UNSAFE_CLASS_NAMES, start=1):
        mask = classes == index
        counts[name] = int(mask.sum())
        ax.scatter(positions[mask, 0], positions[mask, 1], s=6, c=CLASS_COLORS[name],
                   label=f"{name} ({mask.mean():.0%})")
    ax.plot(*positions[0], marker=">", color="k", markersize=10, linestyle="none", label="start")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    mix = env.track.turn_mix()
    ax.set_title(
        f"{env.track.name}: {env.track.length:.0f} m, width {env.track.width:g} m  "
        f"(left {mix['left_m']:.0f} m, right {mix['right_m']:.0f} m, "
        f"straight {mix['straight_m']:.0f} m); colour = maneuver class (the road's)"
    )
    ax.legend(loc="best", fontsize=8, markerscale=2)
    turn_s = _sharpest_turn_s(env)
    env.place(turn_s - 6.0, 0.0, 0.0, 8.0)
    for column, camera in enumerate(("left", "front", "right")):
        cam_ax = fig.add_subplot(grid[1, column])
        cam_ax.imshow(env.render_camera(camera))
        cam_ax.set_title(f"{camera} camera", fontsize=9)
        cam_ax.axis("off")
    suffix = out.suffix.lstrip(".") or "png"
    atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=110, format=suffix))
    plt.close(fig)
    return counts


def _sharpest_turn_s(env: TrackEnv) -> float:
    piece = max(env.track.pieces, key=lambda p: abs(p.curvature))
    return piece.s0

"""Front-facing camera frames rendered with numpy/OpenCV (highway-env renders only top-down).

The track is painted once into a top-down ground texture (grass, asphalt, edge lines, dashed
centre line). A pinhole camera looking at a flat ground plane is a homography, so each frame is
one ``cv2.warpPerspective`` of that texture for the rows below the horizon, plus the sky above.
The left and right cameras of the paper's three-camera set-up are the same camera yawed by
+-gamma (``camera.side_yaw_deg``); left is positive.
"""

from __future__ import annotations

import math
import weakref
import zlib

import cv2
import numpy as np

from sdagger_cli.config.world import CameraConfig
from sdagger_cli.errors import UserInputError, escaped
from sdagger_cli.sim.track import Track

SKY_TOP = np.array([110, 160, 225], np.uint8)
SKY_HORIZON = np.array([200, 220, 240], np.uint8)
GRASS = (70, 125, 55)
ASPHALT = (95, 95, 100)
LINE_WHITE = (235, 235, 235)
LINE_YELLOW = (230, 200, 60)
EDGE_LINE_M = 0.2
CENTRE_LINE_M = 0.15
DASH_M, GAP_M = 3.0, 6.0
MARGIN_M = 30.0
CAMERA_YAWS = {"front": 0.0, "left": 1.0, "right": -1.0}
MAX_TEXTURE_PIXELS = 1 << 28
"""A track's ground texture holds at most 256 Mi pixels (768 MiB of RGB); the shipped tracks
at the default 0.1 m per pixel need 5 to 33 Mi (train), so 0.05 m still fits."""


def texture_shape(track: Track, resolution_m: float) -> tuple[int, int]:
    """(rows, cols) of the track's ground texture at ``resolution_m`` metres per pixel;
    UserInputError naming camera.texture_resolution_m when it exceeds MAX_TEXTURE_PIXELS.
    Cheap: call it before any work."""
    x_min, y_min, x_max, y_max = np.array(track.bounds) + [-MARGIN_M, -MARGIN_M, MARGIN_M, MARGIN_M]
    cols = int(math.ceil((x_max - x_min) / resolution_m))
    rows = int(math.ceil((y_max - y_min) / resolution_m))
    if rows * cols > MAX_TEXTURE_PIXELS:
        raise UserInputError(
            f"config: camera.texture_resolution_m {resolution_m:g} asks for a {cols} x {rows} "
            f"ground texture of track {escaped(track.name)} (over {MAX_TEXTURE_PIXELS} pixels, "
            "768 MiB); use a coarser resolution")
    return rows, cols


def paint_ground_texture(track: Track, resolution_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Top-down RGB texture of the track and the affine map world (x, y) -> texture (col, row)."""
    x_min, _, _, y_max = np.array(track.bounds) + [-MARGIN_M, -MARGIN_M, MARGIN_M, MARGIN_M]
    rows, cols = texture_shape(track, resolution_m)
    world_to_texture = np.array(
        [[1 / resolution_m, 0, -x_min / resolution_m], [0, -1 / resolution_m, y_max / resolution_m]]
    )
    rng = np.random.default_rng(zlib.crc32(track.name.encode()))
    noise = rng.integers(-12, 13, size=(max(rows // 40, 2), max(cols // 40, 2), 1))
    grass = np.clip(np.array(GRASS) + noise, 0, 255).astype(np.uint8)
    texture = cv2.resize(grass, (cols, rows), interpolation=cv2.INTER_LINEAR)

    shift = 4
    scale = float(1 << shift)

    def to_pixels(points: np.ndarray) -> np.ndarray:
        xy1 = np.column_stack([points[:, 0], points[:, 1], np.ones(len(points))])
        return np.round(xy1 @ world_to_texture.T * scale).astype(np.int32)

    centre = track.sample(0.5)
    loop = to_pixels(centre)

    def stroke(points: np.ndarray, width_m: float, color, closed: bool) -> None:
        thickness = max(1, int(round(width_m / resolution_m)))
        cv2.polylines(texture, [points], closed, color, thickness, cv2.LINE_AA, shift)

    stroke(loop, track.width, LINE_WHITE, True)
    stroke(loop, track.width - 2 * EDGE_LINE_M - 0.3, ASPHALT, True)
    period = DASH_M + GAP_M
    s_dense = np.arange(0.0, track.length, 0.5)
    for start in np.arange(0.0, track.length - DASH_M, period):
        chunk = s_dense[(s_dense >= start) & (s_dense <= start + DASH_M)]
        if len(chunk) >= 2:
            stroke(to_pixels(track.poses(chunk)), CENTRE_LINE_M, LINE_YELLOW, False)
    return texture, world_to_texture


_TEXTURES: weakref.WeakKeyDictionary[Track, dict[float, tuple[np.ndarray, np.ndarray]]] = (
    weakref.WeakKeyDictionary())
"""Track -> resolution -> its painted texture (read-only), so that the rigs of one process share
it: a run builds a rig per environment, and painting took about 0.3 s a rig."""


def ground_texture(track: Track, resolution_m: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`paint_ground_texture`, painted once per track and resolution in a process."""
    painted = _TEXTURES.setdefault(track, {})
    if resolution_m not in painted:
        texture, world_to_texture = paint_ground_texture(track, resolution_m)
        texture.setflags(write=False)
        world_to_texture.setflags(write=False)
        painted[resolution_m] = texture, world_to_texture
    return painted[resolution_m]


class CameraRig:
    """Renders frames from a car pose; one ground texture per track, shared by all cameras."""

    def __init__(self, track: Track, cfg: CameraConfig):
        self.track = track
        self.cfg = cfg
        self.texture, self.world_to_texture = ground_texture(track, cfg.texture_resolution_m)
        self.focal = (cfg.width / 2) / math.tan(math.radians(cfg.hfov_deg) / 2)
        self.cx = (cfg.width - 1) / 2
        self.cy = (cfg.height - 1) / 2
        self.first_ground_row = cfg.first_ground_row()
        self._pixel_to_ground = {
            name: self._ground_homography(math.radians(cfg.side_yaw_deg) * sign)
            for name, sign in CAMERA_YAWS.items()
        }
        self._sky = self._paint_sky()

    @property
    def horizon_row(self) -> int:
        """The last image row that shows sky; every row below shows ground."""
        return self.first_ground_row - 1

    def roi_rows(self) -> slice:
        """The paper's ROI: roi_height rows starting roi_top rows below the horizon."""
        top, bottom, _, _ = self.cfg.roi_window()
        return slice(top, bottom)

    def roi(self, frame: np.ndarray) -> np.ndarray:
        """Crop the 59 x 255 region of interest below the horizon (section Data Preprocessing)."""
        _, _, left, right = self.cfg.roi_window()
        return frame[..., self.roi_rows(), left:right, :]

    def _ground_homography(self, yaw: float) -> np.ndarray:
        """3x3 map from pixel (u, v, 1) to the car frame's ground point (forward, left, 1)."""
        f, cx, cy = self.focal, self.cx, self.cy
        pitch = math.radians(self.cfg.pitch_deg)
        h = self.cfg.mount_height_m
        ray = np.array([[1 / f, 0, -cx / f], [0, 1 / f, -cy / f], [0, 0, 1.0]])
        cp, sp = math.cos(pitch), math.sin(pitch)
        # camera axes (right, down, forward) -> car axes (forward, left, down)
        camera_to_car = np.array([[0, -sp, cp], [-1, 0, 0], [0, cp, sp]])
        cyaw, syaw = math.cos(yaw), math.sin(yaw)
        yaw_rot = np.array([[cyaw, -syaw, 0], [syaw, cyaw, 0], [0, 0, 1.0]])
        scale_to_ground = np.diag([h, h, 1.0])
        return scale_to_ground @ yaw_rot @ camera_to_car @ ray

    def ground_to_pixel(self, forward: float, left: float, camera: str = "front"):
        """Image (u, v) of a ground point in the car frame, or None when behind the camera."""
        u, v, w = np.linalg.solve(self._pixel_to_ground[camera], [forward, left, 1.0])
        if w <= 0:
            return None
        return u / w, v / w

    def _paint_sky(self) -> np.ndarray:
        rows = max(self.first_ground_row, 1)  # a horizon above the frame: no sky row
        t = np.linspace(0.0, 1.0, rows)[:, None]
        gradient = SKY_TOP * (1 - t) + SKY_HORIZON * t
        return np.repeat(gradient[:, None, :], self.cfg.width, axis=1).astype(np.uint8)

    def render(self, x: float, y: float, heading: float, camera: str = "front") -> np.ndarray:
        """One height x width x 3 uint8 RGB frame from the car at (x, y, heading)."""
        cfg = self.cfg
        row0 = max(self.first_ground_row, 0)
        frame = np.empty((cfg.height, cfg.width, 3), np.uint8)
        frame[:row0] = self._sky[:row0]
        frame[row0:] = self._warp_ground(x, y, heading, camera, 0, row0, cfg.width,
                                         cfg.height - row0)
        return frame

    def render_roi(self, x: float, y: float, heading: float, camera: str = "front") -> np.ndarray:
        """``roi(render(...))`` without rendering the rest of the frame (all of the ROI lies
        below the horizon): the policy's input at 2.5x fewer pixels."""
        _, _, left, _ = self.cfg.roi_window()
        rows = self.roi_rows()
        return self._warp_ground(x, y, heading, camera, left, rows.start, self.cfg.roi_width,
                                 rows.stop - rows.start)

    def _warp_ground(self, x: float, y: float, heading: float, camera: str, left: int, top: int,
                     width: int, height: int) -> np.ndarray:
        """The ground seen in the pixel window (left, top, width, height): one homography."""
        c, s = math.cos(heading), math.sin(heading)
        car_to_world = np.array([[c, -s, x], [s, c, y], [0, 0, 1.0]])
        world_to_texture = np.vstack([self.world_to_texture, [0, 0, 1.0]])
        offset = np.array([[1, 0, left], [0, 1, top], [0, 0, 1.0]])
        homography = world_to_texture @ car_to_world @ self._pixel_to_ground[camera] @ offset
        return cv2.warpPerspective(
            self.texture,
            homography,
            (width, height),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=GRASS,
        )

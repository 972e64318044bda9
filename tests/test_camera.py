"""Camera frames: shape, horizon, road pixels where the geometry puts them, the road shifting
and bending as it should, the side cameras, and the paper's ROI crop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sdagger_cli.config.load import load_config
from sdagger_cli.sim.camera import CameraRig
from sdagger_cli.sim.env import min_turn_radius
from sdagger_cli.sim.track_file import load_track

CFG = load_config()
MIN_RADIUS = min_turn_radius(CFG.vehicle.length_m, CFG.vehicle.max_wheel_angle_deg)


@pytest.fixture(scope="module")
def track():
    return load_track("train", MIN_RADIUS)


@pytest.fixture(scope="module")
def rig(track):
    return CameraRig(track, CFG.camera)  # paints the ground texture once for the module


@pytest.fixture(scope="module")
def centreline(track):
    return track.sample(0.1)[:, :2]


def car_pose(track, s, lateral=0.0, heading_offset=0.0):
    x, y, heading = track.pose_at(s)
    x, y = x - lateral * math.sin(heading), y + lateral * math.cos(heading)
    return x, y, heading + heading_offset


def is_sky(pixels):
    p = np.asarray(pixels, np.int32)
    return (p[..., 2] > p[..., 1] + 5) & (p[..., 2] > p[..., 0] + 20)


def is_grass(pixels):
    p = np.asarray(pixels, np.int32)
    return (p[..., 1] > p[..., 0] + 20) & (p[..., 1] > p[..., 2] + 20)


def is_grey(pixels):
    p = np.asarray(pixels, np.int32)
    return (np.ptp(p, axis=-1) <= 15) & (p[..., 0] >= 60)


def road_centre_column(frame, row):
    """Mean column of the contiguous non-grass run nearest the image centre in this row."""
    road = ~is_grass(frame[row])
    cols = np.flatnonzero(road)
    assert cols.size, f"no road in row {row}"
    runs = np.split(cols, np.flatnonzero(np.diff(cols) > 1) + 1)
    mid = (frame.shape[1] - 1) / 2
    run = min(runs, key=lambda r: abs(r.mean() - mid))
    return float(run.mean())


def pixel(rig, forward, left, camera="front"):
    u, v = rig.ground_to_pixel(forward, left, camera)
    return int(round(u)), int(round(v))


# ----------------------------------------------------------------------------- basics


def test_frame_shape_and_dtype(rig, track):
    for camera in ("front", "left", "right"):
        frame = rig.render(*car_pose(track, 30.0), camera)
        assert frame.shape == (144, 256, 3)
        assert frame.dtype == np.uint8
        assert frame.flags["C_CONTIGUOUS"]


def test_horizon_row(rig, track):
    cam = CFG.camera
    focal = (cam.width / 2) / math.tan(math.radians(cam.hfov_deg) / 2)
    horizon = (cam.height - 1) / 2 - focal * math.tan(math.radians(cam.pitch_deg))
    assert rig.horizon_row == math.floor(horizon)  # the last row whose centre is above it
    _, v_far = rig.ground_to_pixel(1e6, 0.0)
    assert rig.horizon_row < v_far < rig.horizon_row + 1
    for s, camera in [(30.0, "front"), (200.0, "left"), (700.0, "right"), (1500.0, "front")]:
        frame = rig.render(*car_pose(track, s, lateral=1.0, heading_offset=0.05), camera)
        assert is_sky(frame[: rig.horizon_row + 1]).all()
        assert not is_sky(frame[rig.horizon_row + 1]).any()
        assert not is_sky(frame[rig.horizon_row + 1 :]).any()


# ----------------------------------------------------------------------------- road pixels


@pytest.mark.parametrize("forward", [5.0, 7.0, 10.0, 14.0])
def test_road_between_its_edges_on_a_straight(rig, track, forward):
    """Car centred on the first straight: between the projected edges asphalt or line,
    outside grass."""
    frame = rig.render(*car_pose(track, 30.0))
    half = track.width / 2
    u_left, v = pixel(rig, forward, half)
    u_right, v_right = pixel(rig, forward, -half)
    assert v == v_right and u_left < u_right  # left edge appears left in the image
    margin = max(2, round(0.6 * (u_right - u_left) / track.width))  # 0.6 m in pixels
    inside = frame[v, u_left + margin : u_right - margin + 1]
    assert not is_grass(inside).any()
    assert is_grey(inside).mean() > 0.8  # asphalt, white lines; the yellow dash is narrow
    outside_left = frame[v, max(0, u_left - 10 * margin) : u_left - margin]
    outside_right = frame[v, u_right + margin + 1 : u_right + 10 * margin]
    assert outside_left.size and outside_right.size
    assert is_grass(outside_left).all()
    assert is_grass(outside_right).all()


def assert_pixels_match_geometry(rig, track, centreline, pose, camera="front"):
    """Every sampled ground point 4-14 m ahead shows road when it lies on the road
    (0.6 m clear of its edges), grass when it lies 0.6 m clear outside."""
    x, y, heading = pose
    c, s = math.cos(heading), math.sin(heading)
    frame = rig.render(x, y, heading, camera)
    half = track.width / 2
    checked = {"road": 0, "grass": 0}
    for forward in np.arange(4.0, 14.01, 1.0):
        for left in np.arange(-12.0, 12.01, 0.25):
            projected = rig.ground_to_pixel(forward, left, camera)
            if projected is None:
                continue
            u, v = (int(round(projected[0])), int(round(projected[1])))
            if not (0 <= u < frame.shape[1] and rig.horizon_row < v < frame.shape[0]):
                continue
            # Ground truth from the pixel's own ground point, independent of the renderer.
            gx, gy = x + forward * c - left * s, y + forward * s + left * c
            distance = np.min(np.hypot(centreline[:, 0] - gx, centreline[:, 1] - gy))
            if distance < half - 0.6:
                assert not is_grass(frame[v, u]), (forward, left, frame[v, u])
                checked["road"] += 1
            elif distance > half + 0.6:
                assert is_grass(frame[v, u]), (forward, left, frame[v, u])
                checked["grass"] += 1
    assert checked["road"] > 50 and checked["grass"] > 50, checked
    return frame


@pytest.mark.parametrize(
    ("s", "lateral", "heading_offset", "camera"),
    [
        (30.0, 0.0, 0.0, "front"),
        (30.0, 1.5, 0.0, "front"),
        (30.0, -2.0, 0.1, "front"),
        (125.0, 0.0, 0.0, "front"),  # in the 40 m left turn
        (440.0, 0.5, 0.0, "front"),  # in the 30 m right turn
        (30.0, 0.0, 0.0, "left"),
        (30.0, 0.0, 0.0, "right"),
        (125.0, 1.0, -0.05, "left"),
    ],
)
def test_road_pixels_where_the_geometry_puts_them(
    rig, track, centreline, s, lateral, heading_offset, camera
):
    assert_pixels_match_geometry(
        rig, track, centreline, car_pose(track, s, lateral, heading_offset), camera
    )


# ----------------------------------------------------------------------------- shifts and bends


def rows_at(rig, *distances):
    return [pixel(rig, d, 0.0)[1] for d in distances]


def test_road_shifts_right_when_the_car_is_left_of_centre(rig, track):
    (row,) = rows_at(rig, 10.0)
    centred = road_centre_column(rig.render(*car_pose(track, 30.0)), row)
    assert centred == pytest.approx(rig.cx, abs=2.0)
    shifted_left_car = road_centre_column(rig.render(*car_pose(track, 30.0, lateral=1.5)), row)
    shifted_right_car = road_centre_column(rig.render(*car_pose(track, 30.0, lateral=-1.5)), row)
    expected = rig.ground_to_pixel(10.0, -1.5)[0] - rig.ground_to_pixel(10.0, 0.0)[0]
    assert expected > 10  # 1.5 m at 10 m ahead is many pixels
    assert shifted_left_car - centred == pytest.approx(expected, abs=3.0)
    assert centred - shifted_right_car == pytest.approx(expected, abs=3.0)


def first_piece(track, sign):
    return next(p for p in track.pieces if p.curvature * sign > 0)


@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["left", "right"])
def test_road_ahead_bends_into_the_turn(rig, track, sign):
    near, far = rows_at(rig, 5.0, 16.0)
    straight = rig.render(*car_pose(track, 30.0))
    assert road_centre_column(straight, far) == pytest.approx(
        road_centre_column(straight, near), abs=2.0
    )
    piece = first_piece(track, sign)
    frame = rig.render(*car_pose(track, piece.s0 + 2.0))
    bend = road_centre_column(frame, far) - road_centre_column(frame, near)
    assert -sign * bend > 10, bend  # left turn: the far road is further left (smaller u)
    # And by about what the arc predicts: the centreline 16 m ahead along the arc.
    radius = piece.radius
    angle = 16.0 / radius
    u_arc = rig.ground_to_pixel(radius * math.sin(angle), sign * radius * (1 - math.cos(angle)))[0]
    u_near = rig.ground_to_pixel(5.0, sign * 25.0 / (2 * radius))[0]
    assert bend == pytest.approx(u_arc - u_near, abs=0.35 * abs(u_arc - u_near))


def test_side_cameras_see_the_road_shifted(rig, track):
    pose = car_pose(track, 30.0)
    frames = {camera: rig.render(*pose, camera) for camera in ("front", "left", "right")}
    assert not np.array_equal(frames["left"], frames["front"])
    yaw = math.radians(CFG.camera.side_yaw_deg)
    expected = rig.focal * math.tan(yaw)  # a yaw of gamma moves distant points by f tan(gamma)
    for row in rows_at(rig, 6.0, 10.0):
        front = road_centre_column(frames["front"], row)
        left = road_centre_column(frames["left"], row)
        right = road_centre_column(frames["right"], row)
        assert left - front == pytest.approx(expected, abs=2.0)  # left camera: road to the right
        assert front - right == pytest.approx(expected, abs=2.0)  # right camera: to the left
    assert expected > 3


# ----------------------------------------------------------------------------- ROI


def test_roi_crop(rig, track):
    frame = rig.render(*car_pose(track, 30.0))
    roi = rig.roi(frame)
    assert roi.shape == (59, 255, 3)
    rows = rig.roi_rows()
    assert rows.start > rig.horizon_row
    assert rows.stop - rows.start == 59 and rows.stop <= frame.shape[0]
    left = (frame.shape[1] - 255) // 2
    np.testing.assert_array_equal(roi, frame[rows, left : left + 255])
    assert not is_sky(roi).any()
    assert (~is_grass(roi)).mean() > 0.2  # the road is in view
    batch = np.stack([frame, rig.render(*car_pose(track, 500.0))])
    assert rig.roi(batch).shape == (2, 59, 255, 3)


@pytest.mark.parametrize("camera", ["front", "left", "right"])
def test_render_roi_is_the_crop_of_the_full_frame(rig, track, camera):
    """Rendering only the ROI window gives the very pixels of the full frame's crop."""
    for s in (0.0, 30.0, 250.0, 500.0):
        pose = car_pose(track, s)
        np.testing.assert_array_equal(rig.render_roi(*pose, camera=camera),
                                      rig.roi(rig.render(*pose, camera=camera)))


def test_the_rigs_of_a_track_share_one_read_only_texture_equal_to_a_fresh_painting(track):
    """A process paints a track's texture once per resolution (camera.ground_texture): every
    rig gets that one array, which no renderer may change, equal to the painting it stands for."""
    from dataclasses import replace

    from sdagger_cli.sim.camera import paint_ground_texture

    camera = CFG.camera
    first, second = CameraRig(track, camera), CameraRig(track, camera)
    assert first.texture is second.texture and not first.texture.flags.writeable
    texture, world_to_texture = paint_ground_texture(track, camera.texture_resolution_m)
    np.testing.assert_array_equal(first.texture, texture)
    np.testing.assert_array_equal(first.world_to_texture, world_to_texture)
    coarser = replace(camera, texture_resolution_m=2 * camera.texture_resolution_m)
    other = CameraRig(track, coarser)
    assert other.texture is not first.texture
    np.testing.assert_array_equal(
        other.texture, paint_ground_texture(track, coarser.texture_resolution_m)[0])

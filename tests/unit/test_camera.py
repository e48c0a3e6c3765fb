"""The one camera description (shared/camera.py): the camera file, intrinsics, pixel <-> floor
maths, the mount pose X_BC and a sighting in B, as vision, the sim, the planner and the
dashboard all use them."""

import dataclasses
import math

import cv2
import numpy as np
import pytest

from shared.camera import (DEFAULT_CAMERA_FILE, CameraFile, CameraModel, camera_pose_in_body, default_camera,
                           load_camera_file, sighting_in_body)
from shared.config import ConfigError
from shared.robot import default_robot

ROBOT = default_robot()
CAMERAS = [
    default_camera(),
    CameraFile(width=320, height=240, hfov_deg=60.0, mount_height_m=0.15, tilt_deg=22.0),
    CameraFile(width=800, height=600, hfov_deg=90.0, mount_height_m=0.30, tilt_deg=25.0),
    CameraFile(width=641, height=359, hfov_deg=45.0, mount_height_m=0.5, tilt_deg=5.0),
]
IDS = [f"{c.width}x{c.height}_h{c.mount_height_m}_t{c.tilt_deg}" for c in CAMERAS]


@pytest.mark.parametrize("cam", CAMERAS, ids=IDS)
def test_intrinsics_square_pixels_centred_fx_from_hfov(cam):
    m = CameraModel(cam)
    assert m.f == pytest.approx((cam.width / 2) / math.tan(math.radians(cam.hfov_deg) / 2))
    assert (m.cx, m.cy) == (cam.width / 2 - 0.5, cam.height / 2 - 0.5)
    # the image's left and right edges are hfov apart
    left = math.atan2(m.cx + 0.5, m.f)
    assert 2 * left == pytest.approx(math.radians(cam.hfov_deg))


@pytest.mark.parametrize("cam", CAMERAS, ids=IDS)
def test_principal_point_sees_the_floor_at_h_over_tan_tilt(cam):
    m = CameraModel(cam)
    X, Y = m.ground_point(m.cx, m.cy)
    assert float(X) == pytest.approx(cam.mount_height_m / math.tan(math.radians(cam.tilt_deg)))
    assert float(Y) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("cam", CAMERAS, ids=IDS)
def test_horizon_row_is_where_rays_stop_meeting_the_floor(cam):
    m = CameraModel(cam)
    assert m.v_horizon == pytest.approx(m.cy - m.f * math.tan(math.radians(cam.tilt_deg)))
    assert np.isnan(m.distance_of_row(m.v_horizon - 0.5))
    assert m.distance_of_row(m.v_horizon + 0.5) > 10 * cam.mount_height_m


@pytest.mark.parametrize("cam", CAMERAS, ids=IDS)
def test_projection_matches_opencv_projectpoints(cam):
    m = CameraModel(cam)
    rng = np.random.default_rng(3)
    p_G = np.column_stack([rng.uniform(0.3, 3.0, 50), rng.uniform(-1, 1, 50), rng.uniform(0, 0.3, 50)])
    R_CG = m.R_GC.T
    rvec, _ = cv2.Rodrigues(R_CG)
    tvec = -R_CG @ m.p_GC
    uv_cv = cv2.projectPoints(p_G, rvec, tvec, m.K, None)[0].reshape(-1, 2)
    u, v, z = m.project(p_G)
    assert np.all(z > 0)
    np.testing.assert_allclose(np.column_stack([u, v]), uv_cv, atol=1e-6)


@pytest.mark.parametrize("cam", CAMERAS, ids=IDS)
def test_a_vertical_line_leans_toward_the_nadir_as_vertical_slope_says(cam):
    """Every vertical line of the world points at the vanishing point v_nadir (column cx) below
    the image; vertical_slope is its du/dv at a pixel: 0 in the middle column, a fifth of a
    column per row at the sides of the default view (0.2), opposite on the two sides."""
    m = CameraModel(cam)
    for u, v in [(0.0, 200.0), (639.0, 470.0), (320.0, 300.0), (100.0, 400.0)]:
        X, Y = m.ground_point_of(u, v)
        pu, pv, _ = m.project(np.array([[X, Y, 0.0], [X, Y, 0.05]]))
        assert pu[0] == pytest.approx(u, abs=1e-6) and pv[0] == pytest.approx(v, abs=1e-6)
        assert (pu[1] - pu[0]) / (pv[1] - pv[0]) == pytest.approx(m.vertical_slope(u, v), abs=1e-9)
    assert m.vertical_slope(m.cx, 300.0) == 0.0
    assert m.vertical_slope(0.0, 470.0) == pytest.approx(-m.vertical_slope(2 * m.cx, 470.0))
    assert m.vertical_slope(0.0, 470.0) > 0.0


@pytest.mark.parametrize("cam", CAMERAS, ids=IDS)
def test_ground_point_inverts_projection_of_floor_points(cam):
    m = CameraModel(cam)
    rng = np.random.default_rng(4)
    X = rng.uniform(0.3, 2.0, 200)
    Y = rng.uniform(-0.5, 0.5, 200)
    u, v, _ = m.project(np.column_stack([X, Y, np.zeros_like(X)]))
    X2, Y2 = m.ground_point(u, v)
    np.testing.assert_allclose(X2, X, rtol=1e-9)
    np.testing.assert_allclose(Y2, Y, atol=1e-9)
    np.testing.assert_allclose(m.row_of_distance(X), v, atol=1e-9)
    np.testing.assert_allclose(m.distance_of_row(v), X, rtol=1e-9)


def test_a_floor_line_of_constant_distance_is_one_image_row():
    m = CameraModel(default_camera())
    _, v, _ = m.project(np.column_stack([np.full(9, 1.2), np.linspace(-0.6, 0.6, 9), np.zeros(9)]))
    assert np.ptp(v) < 1e-9


def test_bearing_is_left_positive():
    m = CameraModel(default_camera())
    u, v, _ = m.project(np.array([[1.0, 0.3, 0.0], [1.0, -0.3, 0.0]]))
    assert u[0] < m.cx < u[1]
    b = m.bearing_of_pixel(u, v)
    assert b[0] == pytest.approx(math.atan2(0.3, 1.0)) and b[1] == pytest.approx(-math.atan2(0.3, 1.0))


def test_default_camera_file_sees_0p3_to_2m_ahead():
    cam = load_camera_file(DEFAULT_CAMERA_FILE)
    assert (cam.width, cam.height) == (640, 480) and cam.hfov_deg == pytest.approx(67.4, abs=0.1)
    m = CameraModel(cam)
    v_near, v_far = m.row_of_distance(np.array([0.3, 2.0]))
    assert m.v_horizon + 20 < v_far < v_near < cam.height - 20


def test_default_camera_does_not_see_the_robots_own_front_leg():
    """Leg 1 points straight ahead under the camera: none of it may be in view, through a stride."""
    from shared.kinematics import feet_B_to_L, leg_ik
    from shared.robot import default_robot

    robot = default_robot()
    cam = load_camera_file(DEFAULT_CAMERA_FILE)
    m = CameraModel(cam)
    g = robot.leg
    body_h = robot.stance.body_height_m
    worst = math.inf
    for dx in np.linspace(-0.04, 0.04, 9):                    # stride along x
        for lift in (0.0, 0.02, 0.04):                        # stance and swing heights
            feet_B = robot.neutral_feet_B.copy()
            feet_B[0] += (dx, 0.0, lift)
            p_L = feet_B_to_L(feet_B, robot)[0]
            q1, q2, q3 = leg_ik(p_L[None, :], g)[0]
            knee_L = np.array([(g.l1 + g.l2 * math.cos(q2)) * math.cos(q1),
                               (g.l1 + g.l2 * math.cos(q2)) * math.sin(q1), g.d1 - g.l2 * math.sin(q2)])
            hip_L = np.array([g.l1 * math.cos(q1), g.l1 * math.sin(q1), g.d1])
            s = np.linspace(0, 1, 20)[:, None]
            pts_L = np.vstack([hip_L + s * (knee_L - hip_L), knee_L + s * (p_L - knee_L)])
            pts_B = robot.p_BL_B[0] + pts_L @ robot.R_BL[0].T
            p_G = pts_B + np.array([-cam.mount_x_m, 0.0, body_h])   # camera ground frame
            ahead = p_G[:, 0] > 0
            u, v, z = m.project(p_G[ahead])
            in_view = (z > 0) & (v < cam.height - 0.5) & (u > -0.5) & (u < cam.width - 0.5)
            assert not in_view.any(), f"leg 1 in view at dx={dx}, lift={lift}"
            if len(v):
                worst = min(worst, float(v.min()))
    assert math.isfinite(worst) and worst > cam.height + 40        # with a margin for the servo bodies around the links


def test_camera_file_errors_name_the_file_and_field(tmp_path):
    bad = tmp_path / "cam.toml"
    bad.write_text("width = 640\nheight = 480\nhfov_deg = 250.0\nmount_height_m = 0.2\ntilt_deg = 15.0\n")
    with pytest.raises(ConfigError) as e:
        load_camera_file(bad)
    assert e.value.field == "hfov_deg" and str(bad) in str(e.value)
    bad.write_text("width = 640\nheight = 480\nhfov_deg = 60.0\nmount_height_m = 0.2\ntilt = 15.0\n")
    with pytest.raises(ConfigError) as e:                 # a misspelt field is missing, not defaulted
        load_camera_file(bad)
    assert e.value.field == "tilt_deg" and "missing" in str(e.value)
    bad.write_text('width = "wide"\nheight = 480\nhfov_deg = 60.0\nmount_height_m = 0.2\ntilt_deg = 15.0\n')
    with pytest.raises(ConfigError) as e:
        load_camera_file(bad)
    assert e.value.field == "width"


def test_camera_file_extra_keys_are_ignored_and_geometry_kept(tmp_path):
    f = tmp_path / "cam.toml"
    f.write_text('name = "usb cam"\nfps = 30\nwidth = 320\nheight = 240\nhfov_deg = 60.0\n'
                 'mount_height_m = 0.15\ntilt_deg = 22.0\n')
    cam = load_camera_file(f)
    assert cam == CameraFile(width=320, height=240, hfov_deg=60.0, mount_height_m=0.15, tilt_deg=22.0)


def test_the_shipped_camera_file_is_the_default_camera():
    cam = load_camera_file(None)
    assert cam == default_camera() == load_camera_file(DEFAULT_CAMERA_FILE)
    assert (cam.width, cam.height) == (640, 480)
    assert 0.0 < cam.tilt_deg < 90.0 and cam.mount_height_m > ROBOT.stance.body_height_m
    # the camera sits just in front of the body plate's edge (what the sim renders from)
    assert ROBOT.body.plate_radius_m < cam.mount_x_m < ROBOT.body.plate_radius_m + 0.02


def test_mount_x_is_optional_and_defaults_to_above_the_body_centre(tmp_path):
    f = tmp_path / "cam.toml"
    f.write_text("width = 320\nheight = 240\nhfov_deg = 60.0\nmount_height_m = 0.15\ntilt_deg = 22.0\n")
    assert load_camera_file(f).mount_x_m == 0.0
    f.write_text(f.read_text() + "mount_x_m = 0.07\n")
    assert load_camera_file(f).mount_x_m == 0.07


@pytest.mark.parametrize("line, field", [
    ('width = "640"', "width"),
    ("width = 640.5", "width"),
    ("hfov_deg = 200.0", "hfov_deg"),
    ("mount_height_m = 0.0", "mount_height_m"),
    ("tilt_deg = true", "tilt_deg"),
    ("mount_x_m = 3.0", "mount_x_m"),
])
def test_one_bad_value_names_its_field(tmp_path, line, field):
    good = {"width": "640", "height": "480", "hfov_deg": "67.4", "mount_height_m": "0.2", "tilt_deg": "15.0"}
    name, value = (part.strip() for part in line.split("=", 1))
    good[name] = value
    f = tmp_path / "camera.toml"
    f.write_text("".join(f"{k} = {v}\n" for k, v in good.items()))
    with pytest.raises(ConfigError) as e:
        load_camera_file(f)
    assert e.value.field == field and str(f) in str(e.value)


def test_a_missing_camera_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_camera_file(tmp_path / "nope.toml")


@pytest.mark.parametrize("tilt_deg", [0.0, 20.0, 35.0, 60.0])
def test_mount_pose_tilts_the_optical_axis_down_by_tilt_deg(tilt_deg):
    cam = dataclasses.replace(default_camera(), tilt_deg=tilt_deg, mount_height_m=0.14, mount_x_m=0.06)
    R_BC, p_BC_B = camera_pose_in_body(cam, ROBOT)
    t = math.radians(tilt_deg)
    np.testing.assert_allclose(R_BC[:, 2], [math.cos(t), 0.0, -math.sin(t)], atol=1e-12)   # z_C: optical axis
    np.testing.assert_allclose(R_BC[:, 0], [0.0, -1.0, 0.0], atol=1e-12)                   # x_C: image right
    np.testing.assert_allclose(R_BC @ R_BC.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R_BC) == pytest.approx(1.0)
    np.testing.assert_allclose(p_BC_B, [0.06, 0.0, 0.14 - ROBOT.stance.body_height_m], atol=1e-15)


@pytest.mark.parametrize("cam", CAMERAS, ids=IDS)
def test_mount_pose_agrees_with_the_ground_frame_model(cam):
    """R_BC is R_GC (G and B have the same axes); G sits under the optical centre."""
    R_BC, p_BC_B = camera_pose_in_body(cam, ROBOT)
    m = CameraModel(cam)
    np.testing.assert_allclose(R_BC, m.R_GC, atol=1e-15)
    assert p_BC_B[2] + ROBOT.stance.body_height_m == pytest.approx(m.p_GC[2])


def test_a_floor_point_seen_by_the_camera_comes_back_as_the_same_point_in_B():
    """Project a floor point in B through X_BC and the pinhole, take the detector's distance and
    bearing of that pixel, and `sighting_in_body` gives the point back."""
    cam = default_camera()
    m = CameraModel(cam)
    R_BC, p_BC_B = camera_pose_in_body(cam, ROBOT)
    for p_B in ([1.0, 0.0], [0.6, 0.2], [1.8, -0.4]):
        p_B3 = np.array([p_B[0], p_B[1], -ROBOT.stance.body_height_m])        # on the floor
        p_C = R_BC.T @ (p_B3 - p_BC_B)
        u, v = m.cx + m.f * p_C[0] / p_C[2], m.cy + m.f * p_C[1] / p_C[2]
        distance, _lateral = m.ground_point(u, v)
        bearing = m.bearing_of_pixel(u, v)
        np.testing.assert_allclose(sighting_in_body(float(distance), float(bearing), cam), p_B, atol=1e-9)


def test_sighting_bearing_is_clipped_so_the_offset_stays_finite():
    cam = default_camera()
    x, y = sighting_in_body(1.0, math.pi / 2, cam)
    assert x == pytest.approx(cam.mount_x_m + 1.0) and math.isfinite(y) and y > 0


def test_focal_length_scales_with_the_image_width():
    m = CameraModel(default_camera())
    assert 2 * math.degrees(math.atan(320 / m.focal_length_px())) == pytest.approx(67.4)
    assert m.focal_length_px(320) == pytest.approx(m.f / 2)

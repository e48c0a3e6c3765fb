"""drake_model.vtk_camera and drake_model.fxaa: the sim camera's frame drawn by VTK, its FXAA on the CPU.

RenderEngineVtk (through an RgbdSensor, drake_model.camera) is the reference, on the shipped
scenarios' three lightings (the sun overhead on a plain floor, a lamp on tiles, a low sun
casting shadows on wood): with VTK's own FXAA pass the frame is RenderEngineVtk's to the bit
(the same pipeline); with the CPU's FXAA the same within a grey level or two but for a few
pixels; without FXAA the same but along edges; and the vision pipeline finds the same obstacle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pydrake", reason="Drake is part of the laptop install (extra 'full')")
pytest.importorskip("vtk", reason="VTK is part of the laptop install (extra 'full')")

import cv2  # noqa: E402
from pydrake.systems.framework import DiagramBuilder  # noqa: E402

from drake_model.camera import FAR_M, NEAR_M, add_camera, color_image  # noqa: E402
from drake_model.fxaa import fxaa  # noqa: E402
from drake_model.vtk_camera import VtkCamera, projection_matrix  # noqa: E402
from drake_model.world import build_world, set_robot_pose  # noqa: E402
from services.vision.node import VisionConfig, load_setup  # noqa: E402
from services.vision.pipeline import Pipeline  # noqa: E402
from shared.bus import DEPLOY_DIR  # noqa: E402
from shared.camera import CameraModel, default_camera  # noqa: E402
from shared.scenario import load_scenario  # noqa: E402
from shared.service import load_config  # noqa: E402

SCENARIOS = DEPLOY_DIR.parent / "drake_model" / "scenarios"


@pytest.fixture(scope="module", params=["paper_one_box", "tiles_lamp", "wood_low_sun"])
def frames(request):
    """RenderEngineVtk's frames of one scenario and VtkCamera's (by anti-aliasing mode): the robot
    at its start, and 5 cm on, turned 0.1 rad."""
    scn = load_scenario(SCENARIOS / f"{request.param}.toml")
    builder = DiagramBuilder()
    world = build_world(builder, scn)
    sensor = add_camera(builder, world)
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    pctx = world.plant.GetMyMutableContextFromRoot(ctx)
    camera = VtkCamera(world, ctx)
    (sx, sy), yaw = scn.start_xy, scn.start_yaw
    out = []
    for dx, dyaw in ((0.0, 0.0), (0.05, 0.1)):
        set_robot_pose(world.plant, pctx, (sx + dx * math.cos(yaw), sy + dx * math.sin(yaw), yaw + dyaw),
                       instance=world.robot)
        ours = {}
        for mode in ("cpu", "vtk", "off"):
            camera.set_fxaa(mode)
            ours[mode] = camera.render(bgr=True)
        camera.set_fxaa("auto")
        camera.render(bgr=True)                     # "auto" picks by the frame before
        ours["auto"] = camera.render(bgr=True)
        ours["auto_used_vtk"] = camera._vtk_fxaa
        out.append((color_image(sensor, ctx, bgr=True), ours))
    return request.param, out


def _diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    assert a.shape == b.shape and a.dtype == b.dtype == np.uint8
    return np.abs(a.astype(np.int16) - b.astype(np.int16)).max(axis=2)


# Shadows (wood_low_sun) differ a little however the frame is anti-aliased: this VTK (9.7) and the
# one inside pydrake 1.51 sample the shadow map a little differently, by up to 6 grey levels in
# a few thousand pixels of the shadowed floor.
SHADOWS = "wood_low_sun"


def test_with_vtks_fxaa_pass_the_frame_is_render_engine_vtks(frames):
    """The same scene, lights, passes, window and projection as RenderEngineVtk: the same frame
    to the bit without shadows."""
    name, pairs = frames
    for ref, ours in pairs:
        if name != SHADOWS:
            np.testing.assert_array_equal(ours["vtk"], ref, err_msg=name)
        else:
            d = _diff(ref, ours["vtk"])
            assert d.max() <= 8 and d.mean() < 0.1, name


def test_with_the_cpus_fxaa_the_frame_is_render_engine_vtks_within_a_grey_level_or_two(frames):
    name, pairs = frames
    for ref, ours in pairs:
        d = _diff(ref, ours["cpu"])
        if name == SHADOWS:                                 # the shadow map's differences, as above
            d = np.where(_diff(ref, ours["vtk"]) > 0, 0, d)
        assert d.mean() < 0.02, name
        assert (d > 2).sum() <= 60, name                    # of 307,200 pixels
        assert d.max() <= 32, name


def test_auto_takes_vtks_pass_for_a_frame_of_many_edges_and_the_cpus_otherwise(frames):
    """A textured floor's grout and seams (tiles_lamp, wood_low_sun) give tens of thousands of
    edge pixels, the plain floor (paper_one_box) a few thousand."""
    name, pairs = frames
    for _ref, ours in pairs:
        assert ours["auto_used_vtk"] == (name in ("tiles_lamp", "wood_low_sun")), name
        np.testing.assert_array_equal(ours["auto"], ours["vtk" if ours["auto_used_vtk"] else "cpu"])


def test_without_fxaa_the_frame_differs_only_along_edges(frames):
    """What the anti-aliasing changes: pixels on edges, a few thousand at most."""
    name, pairs = frames
    for ref, ours in pairs:
        d = _diff(ref, ours["off"])
        off = d > 8
        assert 0 < off.sum() and off.mean() < 0.02, name
        gray = cv2.cvtColor(ref, cv2.COLOR_BGR2GRAY)
        band = cv2.dilate(cv2.Canny(gray, 8, 24), np.ones((5, 5), np.uint8)) > 0
        assert (off & ~band).sum() <= 0.02 * off.sum() + 5, name   # the differences lie along edges


def test_vision_finds_the_same_obstacle_in_both_frames(frames):
    name, pairs = frames
    cfg = load_config(VisionConfig, str(DEPLOY_DIR / "vision.toml"), [])
    camera, cal = load_setup(cfg, str(DEPLOY_DIR / "vision.toml"))
    pipe = Pipeline(camera, cfg.pipeline, cal)
    for ref, ours in pairs:
        a, b = pipe.process(ref), pipe.process(ours["cpu"])
        assert a.obstacle and b.obstacle, name
        assert b.blob.distance_m == pytest.approx(a.blob.distance_m, rel=0.002), name
        assert b.blob.bearing_rad == pytest.approx(a.blob.bearing_rad, abs=0.001), name
        assert b.blob.area_px == pytest.approx(a.blob.area_px, rel=0.005), name


def test_fxaa_leaves_flat_regions_and_blends_a_jagged_edge():
    """A dark region whose border steps one pixel every 8 columns (an aliased line): pixels away
    from the border stay as they are; pixels along it take values between the two sides."""
    h, w = 40, 64
    img = np.full((h, w, 3), 200, np.uint8)
    for x in range(w):
        img[: 12 + x // 8, x] = 30
    out = fxaa(img)
    assert out.shape == img.shape and out.dtype == np.uint8
    changed = np.any(out != img, axis=2)
    assert changed.sum() > 0
    ys, xs = np.nonzero(changed)
    border = 12 + xs // 8
    assert np.all(np.abs(ys - border) <= 1)                  # only next to the border
    assert np.all((out[changed] > 30) & (out[changed] < 200))
    np.testing.assert_array_equal(fxaa(np.full((h, w, 3), 90, np.uint8)), np.full((h, w, 3), 90, np.uint8))


@pytest.mark.parametrize("size", [(640, 480), (320, 240), (480, 640)])
def test_projection_matrix_is_the_pinhole_model(size):
    """A point (x, y, z) of the camera frame (x right, y down, z forward) lands at window
    coordinates (cx + f x / z, cy + f y / z) from the top left; the clipping planes at depth -1, +1."""
    w, h = size
    m = CameraModel(default_camera())
    f, cx, cy = m.f * w / m.width, (w - 1) / 2, (h - 1) / 2
    T = projection_matrix(w, h, f, f, cx, cy, NEAR_M, FAR_M)
    for x, y, z in [(0.0, 0.0, 1.0), (0.3, -0.2, 2.0), (-0.5, 0.4, 0.7), (0.0, 0.0, NEAR_M), (0.0, 0.0, FAR_M)]:
        clip = T @ np.array([x, -y, -z, 1.0])                   # VTK's eye frame: y up, looking along -z
        ndc = clip[:3] / clip[3]
        u, v_up = (ndc[0] + 1.0) * w / 2, (ndc[1] + 1.0) * h / 2
        assert u == pytest.approx(cx + f * x / z)
        assert h - v_up == pytest.approx(cy + f * y / z)
        if z in (NEAR_M, FAR_M):
            assert ndc[2] == pytest.approx(-1.0 if z == NEAR_M else 1.0)


def test_a_shape_it_does_not_draw_is_an_error_naming_it_and_the_way_out():
    from pydrake.geometry import Capsule, PerceptionProperties

    with pytest.raises(ValueError, match=r"not Capsule.*camera_renderer=drake"):
        VtkCamera._actor(object(), Capsule(0.05, 0.2), PerceptionProperties())

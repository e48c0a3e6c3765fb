"""The paper's pipeline (section III) and the robust method, against ground truth drawn with the
tilted pinhole camera.

Test sets (services.vision.synth): dark boxes of 0.08-0.3 m at 0.3-2.0 m ahead (nearest base
edge), offset sideways, some yawed, on plain and lightly textured floors, each under no noise,
2 % salt-and-pepper and Gaussian sensor noise (sigma 8), plus empty floors; for the default
camera file and two others (different resolution, field of view, height and tilt). Pass marks
(issue 4): detection >= 98 %, false positives <= 2 %, distance error <= 10 % on every positive
and median <= 5 %, bearing error <= 0.05 rad; both methods (`method = "robust"`, the default,
and `"paper"`) are held to them. The realistic set (real floors, light, shadows, blur, JPEG)
is in test_vision_realistic.py.
"""

import functools
import math

import cv2
import numpy as np
import pytest

from services.vision import synth
from services.vision.naive import NaivePipeline
from services.vision.pipeline import FrameError, Pipeline, PipelineConfig, auto_threshold, otsu, to_gray
from services.vision.synth import Box, Scene, render
from shared.camera import DEFAULT_CAMERA_FILE, CameraModel, load_camera_file

DEFAULT_CAM = load_camera_file(DEFAULT_CAMERA_FILE)
PAPER = PipelineConfig(method="paper")
OTHER_CAMS = synth.OTHER_CAMERAS
SETS = synth.rendered_sets(DEFAULT_CAM)


@functools.lru_cache(maxsize=None)
def _samples(name):
    cam, n_boxes, n_empty, seed = SETS[name]
    return synth.test_set(cam, n_boxes=n_boxes, n_empty=n_empty, seed=seed)


@pytest.fixture(scope="module", params=[(n, m) for n in SETS for m in ("robust", "paper")],
                ids=[f"{n}-{m}" for n in SETS for m in ("robust", "paper")])
def scored(request):
    name, method = request.param
    cam = SETS[name][0]
    pipe = Pipeline(cam, PipelineConfig(method=method))
    results = [(s, pipe.process(s.image)) for s in _samples(name)]
    return f"{name} ({method})", cam, results


def test_detection_rate_is_at_least_98_percent(scored):
    name, _, results = scored
    pos = [(s, d) for s, d in results if s.distance_m is not None]
    missed = [(s.noise, s.boxes[0]) for s, d in pos if not d.obstacle]
    assert len(pos) >= 90
    assert 1 - len(missed) / len(pos) >= 0.98, f"{name}: missed {missed}"


def test_false_positives_on_empty_floors_are_at_most_2_percent(scored):
    name, _, results = scored
    neg = [(s, d) for s, d in results if s.distance_m is None]
    fps = [(s.noise, s.tags, d.blob.bbox) for s, d in neg if d.obstacle]
    assert len(neg) >= 30
    assert len(fps) / len(neg) <= 0.02, f"{name}: false positives {fps}"


def test_ground_distance_error_within_10_percent_each_and_5_percent_median(scored):
    name, _, results = scored
    errs = [(abs(d.blob.distance_m - s.distance_m) / s.distance_m, s) for s, d in results
            if s.distance_m is not None and d.obstacle]
    worst, s = max(errs, key=lambda e: e[0])
    assert worst <= 0.10, f"{name}: {worst:.3f} at {s.distance_m:.3f} m ({s.noise}, {s.boxes[0]})"
    assert float(np.median([e for e, _ in errs])) <= 0.05


def test_bearing_error_within_0p05_rad(scored):
    """Bearing of the middle of the nearest base edge (unyawed boxes: it is well defined)."""
    name, _, results = scored
    errs = [(abs(d.blob.bearing_rad - s.bearing_rad), s) for s, d in results
            if s.distance_m is not None and d.obstacle and not s.tags["yawed"]]
    assert len(errs) >= 60
    worst, s = max(errs, key=lambda e: e[0])
    assert worst <= 0.05, f"{name}: {worst:.3f} rad ({s.noise}, {s.boxes[0]})"


def test_a_yawed_boxs_bearing_lies_within_its_base(scored):
    name, _, results = scored
    yawed = [(s, d) for s, d in results if s.distance_m is not None and d.obstacle and s.tags["yawed"]]
    assert yawed
    for s, d in yawed:
        lo, hi = synth.bearing_span(s.boxes[0])
        assert lo - 0.01 <= d.blob.bearing_rad <= hi + 0.01, f"{name}: {s.boxes[0]}"


def test_width_at_the_base_matches_an_unyawed_box(scored):
    name, _, results = scored
    errs = [abs(d.blob.width_m - s.boxes[0].size_m[1]) for s, d in results
            if s.distance_m is not None and d.obstacle and s.boxes[0].yaw_rad == 0.0 and s.noise == "none"]
    assert errs and max(errs) < 0.03, name


# ------------------------------------------------------------------ choosing the obstacle

def _two_boxes(cam, rng, near_d, far_d):
    m = CameraModel(cam)
    half = math.atan((cam.width / 2) / m.f)
    near = Box(near_d + 0.06, -0.25 * near_d * math.tan(half) - 0.06, (0.12, 0.12, 0.12))
    far = Box(far_d + 0.15, 0.5 * far_d * math.tan(half), (0.3, 0.3, 0.3))
    return near, far


@pytest.mark.parametrize("cam", [DEFAULT_CAM, *OTHER_CAMS.values()], ids=["default", *OTHER_CAMS])
def test_with_several_blobs_the_nearest_is_the_obstacle(cam):
    rng = np.random.default_rng(5)
    pipe = Pipeline(cam)
    for near_d, far_d in [(0.5, 1.2), (0.8, 1.8), (0.4, 0.9), (1.0, 1.6)]:
        near, far = _two_boxes(cam, rng, near_d, far_d)
        assert synth.box_base_in_view(cam, near) and synth.box_base_in_view(cam, far)
        det = pipe.process(synth.salt_and_pepper(render(cam, Scene(boxes=(near, far))), 0.02, rng))
        d_true, b_true = synth.truth(near)
        assert det.obstacle and det.n_blobs == 2
        assert abs(det.blob.distance_m - d_true) / d_true < 0.05
        assert abs(det.blob.bearing_rad - b_true) < 0.05
        assert det.blobs[1].distance_m > det.blob.distance_m


def test_select_largest_is_the_papers_rule():
    """(The paper's method: the robust one cuts blobs at max_range_m's row, so a far, tall box's
    area is only its part nearer than that.)"""
    cam = DEFAULT_CAM
    near, far = _two_boxes(cam, None, 0.8, 1.2)
    img = render(cam, Scene(boxes=(near, far)))
    largest = Pipeline(cam, PipelineConfig(method="paper", select="largest")).process(img)
    nearest = Pipeline(cam, PAPER).process(img)
    assert largest.blob.area_px > nearest.blob.area_px
    assert largest.blob.distance_m == pytest.approx(synth.truth(far)[0], rel=0.05)


def test_corridor_and_range_limit_which_blobs_count():
    cam = DEFAULT_CAM
    side = Box(1.1, 0.6, (0.2, 0.2, 0.2))
    ahead = Box(1.6, 0.0, (0.2, 0.2, 0.2))
    img = render(cam, Scene(boxes=(side, ahead)))
    assert Pipeline(cam).process(img).blob.lateral_m == pytest.approx(0.6, abs=0.03)
    corridor = Pipeline(cam, PipelineConfig(corridor_half_width_m=0.3)).process(img)
    assert corridor.n_blobs == 1 and corridor.blob.distance_m == pytest.approx(1.5, rel=0.03)
    # a box straddling the corridor's edge still counts
    edge = Pipeline(cam, PipelineConfig(corridor_half_width_m=0.55)).process(img)
    assert edge.n_blobs == 2
    near_only = Pipeline(cam, PipelineConfig(max_range_m=1.2)).process(img)
    assert near_only.n_blobs == 1 and near_only.blob.lateral_m > 0.5


def test_roi_excludes_the_image_outside_it():
    cam = DEFAULT_CAM
    img = render(cam, Scene(boxes=(Box(1.1, 0.6, (0.2, 0.2, 0.2)),)))
    assert Pipeline(cam).process(img).obstacle
    assert not Pipeline(cam, PipelineConfig(roi=(0.5, 0.0, 1.0, 1.0))).process(img).obstacle


def test_blobs_wholly_above_the_horizon_are_not_obstacles():
    cam = DEFAULT_CAM
    img = render(cam, Scene())
    m = CameraModel(cam)
    img[10:int(m.v_horizon) - 5, 100:300] = 20                # a dark picture on the far wall
    det = Pipeline(cam).process(img)
    assert not det.obstacle


def test_obstacle_nearer_than_the_view_reports_the_bottom_row_and_base_cut():
    """Its base is below the view: the distance is that of the view's lower edge (an upper bound)."""
    cam = DEFAULT_CAM
    m = CameraModel(cam)
    near_edge = float(m.distance_of_row(cam.height - 0.5))
    img = render(cam, Scene(boxes=(Box(near_edge - 0.05 + 0.06, 0.0, (0.12, 0.12, 0.3)),)))
    det = Pipeline(cam).process(img)
    assert det.obstacle and det.blob.base_cut
    assert det.blob.distance_m == pytest.approx(near_edge, rel=1e-6)


# ------------------------------------------------------------------ the stages

def test_stages_follow_the_paper_gray_binary_morphology_edges_filled():
    cam = DEFAULT_CAM
    rng = np.random.default_rng(6)
    box = Box(1.0, 0.0, (0.25, 0.25, 0.25), color=(0.1, 0.1, 0.1))
    img = render(cam, Scene(boxes=(box,)))
    m = CameraModel(cam)
    u, v, _ = m.project(np.array([[box.x_m - 0.125, 0.0, 0.1]]))
    cu, cv = int(u[0]), int(v[0])
    img[cv - 3:cv + 4, cu - 3:cu + 4] = 240                  # a light label on the box: a hole
    img = synth.salt_and_pepper(img, 0.02, rng)
    det = Pipeline(cam, PAPER).process(img, keep_stages=True)
    st = det.stages
    assert st.gray.shape == (cam.height, cam.width)
    # eq. 3: gray >= T -> 0, gray < T -> 255
    assert np.all(st.binary[st.gray >= det.threshold] == 0) and np.all(st.binary[st.gray < det.threshold] == 255)
    # the binary image has the pepper as isolated dots; erosion + dilation removed them
    n_bin = cv2.connectedComponents(st.binary)[0] - 1
    n_mask = cv2.connectedComponents(st.mask)[0] - 1
    assert n_bin > 100 and n_mask == 1
    # Sobel edges are the mask's outline, on the mask's side
    assert np.all(st.mask[st.edges > 0] == 255)
    assert 0 < np.count_nonzero(st.edges) < 0.2 * np.count_nonzero(st.mask)
    # filling the contours closes the label's hole: filled has it, the mask does not
    assert st.mask[cv, cu] == 0 and st.filled[cv, cu] == 255
    assert np.count_nonzero(st.filled) == det.blob.area_px


def test_fixed_threshold_mode_uses_eq3_with_the_given_t():
    cam = DEFAULT_CAM
    img = np.tile(np.linspace(0, 255, cam.width).astype(np.uint8), (cam.height, 1))
    det = Pipeline(cam, PipelineConfig(method="paper", threshold_mode="fixed", threshold=100, erode_px=0,
                                       dilate_px=0)).process(img, keep_stages=True)
    assert det.threshold == 100
    assert np.array_equal(det.stages.binary == 255, img < 100)


def test_otsu_splits_two_modes_half_way_between_them():
    hist = np.zeros(256)
    hist[40] = 1000
    hist[190] = 9000
    k, dark, bright, sigma, share = otsu(hist)
    assert 100 <= k + 1 <= 130 and dark == 40 and bright == 190 and sigma == 0 and share == 0.9
    T, floor = auto_threshold(hist, 30.0, 4.0)
    assert 40 < T <= 160 and floor == 190


def test_auto_threshold_stays_below_the_floors_noise():
    rng = np.random.default_rng(7)
    floor = np.clip(rng.normal(180, 10, 100_000), 0, 255).astype(np.uint8)
    hist = np.bincount(floor, minlength=256)
    T, _ = auto_threshold(hist, 30.0, 4.0)
    assert T is not None and np.mean(floor < T) < 1e-3


@pytest.mark.parametrize("case", ["gaussian_sigma15", "salt_pepper_5pct", "dark_floor_with_salt",
                                  "textured_noisy", "uniform_gray", "black_image"])
def test_empty_floors_give_no_false_positive(case):
    cam = DEFAULT_CAM
    rng = np.random.default_rng(8)
    if case == "dark_floor_with_salt":
        img = render(cam, Scene(floor_color=(0.35, 0.35, 0.35), wall_color=(0.4, 0.4, 0.4)))
        img[rng.random(img.shape[:2]) < 0.02] = 255
    elif case == "uniform_gray":
        img = np.full((cam.height, cam.width, 3), 128, np.uint8)
    elif case == "black_image":
        img = np.zeros((cam.height, cam.width, 3), np.uint8)
    else:
        texture = 0.04 if case == "textured_noisy" else 0.0
        img = render(cam, Scene(floor_texture=texture))
        img = synth.salt_and_pepper(img, 0.05, rng) if case == "salt_pepper_5pct" else \
            synth.gaussian_noise(img, 15.0 if case == "gaussian_sigma15" else 8.0, rng)
    assert not Pipeline(cam).process(img).obstacle


def test_a_bright_band_past_the_floors_end_is_not_taken_for_the_floor():
    """A finite floor (as in the Drake world, 10 m): light sky between its far edge and the horizon
    is a small bright class in the floor rows' histogram; the floor is the gray below it."""
    cam = DEFAULT_CAM
    box = Box(1.75, 0.35, (0.1, 0.1, 0.25), color=(0.03, 0.03, 0.03))
    img = render(cam, Scene(boxes=(box,), floor_color=(0.55, 0.55, 0.55), wall_color=(0.8, 0.9, 1.0),
                            floor_end_m=10.0))
    det = Pipeline(cam).process(img)
    d_true, b_true = synth.truth(box)
    assert det.obstacle and det.n_blobs == 1
    assert abs(det.blob.distance_m - d_true) / d_true < 0.03 and abs(det.blob.bearing_rad - b_true) < 0.02
    assert not Pipeline(cam).process(render(cam, Scene(floor_color=(0.55,) * 3, wall_color=(0.8, 0.9, 1.0),
                                                       floor_end_m=10.0))).obstacle


def test_a_dark_background_past_the_floors_end_is_beyond_the_range_limit():
    cam = DEFAULT_CAM
    img = render(cam, Scene(wall_color=(0.02, 0.02, 0.02), floor_end_m=8.0))
    assert not Pipeline(cam).process(img).obstacle
    assert Pipeline(cam, PipelineConfig(method="paper", max_range_m=0.0)).process(img).obstacle   # no limit: 8 m


def test_an_obstacle_less_dark_than_min_contrast_is_not_one():
    cam = DEFAULT_CAM
    floor = 0.7
    faint = render(cam, Scene(boxes=(Box(1.0, 0.0, color=(floor - 0.05,) * 3),), floor_color=(floor,) * 3))
    clear = render(cam, Scene(boxes=(Box(1.0, 0.0, color=(floor - 0.25,) * 3),), floor_color=(floor,) * 3))
    assert not Pipeline(cam).process(faint).obstacle
    assert Pipeline(cam).process(clear).obstacle


def test_jpeg_compression_does_not_move_the_distance():
    cam = DEFAULT_CAM
    box = Box(1.4, -0.2, (0.2, 0.2, 0.2))
    img = render(cam, Scene(boxes=(box,), floor_texture=0.03))
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 75])
    gray = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    det = Pipeline(cam).process(gray)
    d_true, b_true = synth.truth(box)
    assert abs(det.blob.distance_m - d_true) / d_true < 0.05 and abs(det.blob.bearing_rad - b_true) < 0.02


# ------------------------------------------------------------------ fast == naive

def test_fast_and_naive_pipelines_find_the_same_obstacle():
    cam = DEFAULT_CAM
    samples = synth.test_set(cam, n_boxes=8, n_empty=2, seed=21)
    fast, naive = Pipeline(cam, PAPER), NaivePipeline(cam, PAPER)
    for s in samples:
        a, b = fast.process(s.image), naive.process(s.image)
        assert a.obstacle == b.obstacle and a.threshold == b.threshold
        if a.obstacle:
            assert a.blob.area_px == b.blob.area_px and a.blob.bbox == b.blob.bbox
            assert a.blob.distance_m == pytest.approx(b.blob.distance_m, abs=1e-12)
            assert a.blob.centroid == pytest.approx(b.blob.centroid, abs=1e-6)


# ------------------------------------------------------------------ bad frames

def test_bad_frames_raise_frame_error_with_the_reason():
    with pytest.raises(FrameError, match="320x240, the camera file says 640x480"):
        to_gray(np.zeros((240, 320, 3), np.uint8), 640, 480)
    with pytest.raises(FrameError, match="8-bit"):
        to_gray(np.zeros((480, 640), np.float32), 640, 480)
    with pytest.raises(FrameError, match="not an 8-bit image"):
        to_gray(b"jpeg bytes", 640, 480)
    with pytest.raises(FrameError, match="shape"):
        to_gray(np.zeros((480, 640, 2), np.uint8), 640, 480)
    with pytest.raises(FrameError):
        Pipeline(DEFAULT_CAM).process(np.zeros((10, 10), np.uint8))


def test_detection_json_has_the_spec_fields():
    det = Pipeline(DEFAULT_CAM).process(render(DEFAULT_CAM, Scene(boxes=(Box(1.0, 0.2),))))
    out = det.to_json("a.png")
    for key in ("image", "obstacle", "area_px", "bbox", "centroid", "bearing_rad", "distance_m", "distance_area_m"):
        assert key in out
    assert out["obstacle"] is True and len(out["bbox"]) == 4 and len(out["centroid"]) == 2
    assert out["bearing_rad"] > 0 and out["distance_area_m"] is None
    empty = Pipeline(DEFAULT_CAM).process(render(DEFAULT_CAM, Scene())).to_json("b.png")
    assert empty["obstacle"] is False and empty["distance_m"] is None and empty["area_px"] == 0


def test_pipeline_config_rejects_bad_values():
    for kw in ({"threshold": 0}, {"erode_px": -1}, {"roi": (0.5, 0.0, 0.4, 1.0)}, {"min_area_px": 0},
               {"corridor_half_width_m": -1.0}, {"base_band_px": 0}):
        with pytest.raises(ValueError):
            PipelineConfig(**kw)


def _checks_of(pipe, img):
    det = pipe.process(img)
    return det, det.blobs + det.rejected


def test_a_streak_along_the_floor_is_not_a_box_though_its_bbox_is_tall():
    """A leg's long shadow (or a plank's dark edge) seen along the floor leans away from its
    base: its bounding box is as tall as a 4 cm box's at its base, but over the base's own
    columns it is a thin band (the low-sun scenario's false stop, the realistic set's
    real_23_0144). A box of the same height in the image is kept."""
    cam = load_camera_file(DEFAULT_CAMERA_FILE)
    pipe = Pipeline(cam, PipelineConfig())
    img = render(cam, Scene())
    # a sharp dark parallelogram, 40 px thick, from (80, 440) up and to the right to (200, 350)
    pts = np.array([[80, 420], [200, 330], [200, 370], [80, 460]], np.int32)
    cv2.fillPoly(img, [pts], (30, 30, 30))
    det, found = _checks_of(pipe, img)
    assert not det.obstacle
    (streak,) = [b for b in found if b.bbox[0] <= 95]
    assert streak.rejected.startswith("flat")
    # (the old rule, the bbox's top row, would have let it through as a 4 cm box)
    assert pipe.checks.height_at_base(streak.distance_m, streak.bbox[1]) >= pipe.cfg.min_height_m
    # the same rows as an upright block over its base: an obstacle
    img2 = render(cam, Scene())
    img2[streak.bbox[1]:460, 80:120] = 30
    det2 = pipe.process(img2)
    assert det2.obstacle and abs(det2.blob.bbox[1] - streak.bbox[1]) <= 2


def test_a_cut_blob_with_a_far_side_sharp_only_in_part_is_the_robots_shadow():
    """A blob cut by the image's last row is judged by its far side as a whole (the median of its
    column groups): a shadow whose far side is sharp only where it crosses a seam is rejected;
    one sharp all along (a box nearer than the view) is kept. (Here 100 of its 240 columns are
    sharp: the sharpest 30 % of the groups, the base's rule, would have let it through.)"""
    cam = load_camera_file(DEFAULT_CAMERA_FILE)
    pipe = Pipeline(cam, PipelineConfig())
    floor = render(cam, Scene()).astype(np.float32)
    ramp = np.clip((np.arange(480)[:, None] - 400.0) / 24.0, 0.0, 1.0)       # a soft far side, 24 px
    shade = np.ones((480, 640), np.float32)
    shade[:, 200:440] = 1.0 - 0.8 * ramp
    shade[:, 200:300] = np.where(np.arange(480)[:, None] >= 424, 0.2, 1.0)   # sharp where it meets a seam
    shaded = np.clip(floor * shade[..., None], 0, 255).astype(np.uint8)
    det, found = _checks_of(pipe, shaded)
    cut = [b for b in found if b.base_cut]
    assert cut and all(b.rejected.startswith("soft far side") for b in cut) and not det.obstacle
    sharp = floor.copy()
    sharp[424:, 200:440] *= 0.2
    det2 = pipe.process(np.clip(sharp, 0, 255).astype(np.uint8))
    assert det2.obstacle and det2.blob.base_cut


def _floor_with(cam, *shapes):
    """The default rendered empty floor with each (polygon, share of its brightness) drawn on it."""
    img = render(cam, Scene()).astype(np.float32)
    for pts, share in shapes:
        m = np.zeros(img.shape[:2], np.uint8)
        cv2.fillPoly(m, [np.asarray(pts, np.int32)], 1)
        img[m > 0] *= share
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def test_a_dark_patch_between_leaning_seams_is_not_a_box():
    """A plank in the robot's shadow is a dark patch whose left and right sides are seams
    leaning toward the horizon (real_43_0270: reported as a box at 0.25 m): sharp all round,
    tall enough, but neither side follows a vertical line. A block with upright sides over the
    same rows is a box."""
    cam = load_camera_file(DEFAULT_CAMERA_FILE)
    pipe = Pipeline(cam, PipelineConfig())
    leaning = _floor_with(cam, ([[200, 380], [320, 380], [410, 455], [290, 455]], 0.3))   # 1.2 px a row
    det, found = _checks_of(pipe, leaning)
    assert not det.obstacle
    (patch,) = found
    assert patch.rejected.startswith("leaning sides")
    assert Pipeline(cam, PipelineConfig(vertical_sides=False)).process(leaning).obstacle   # (without the check)
    upright = _floor_with(cam, ([[270, 380], [360, 380], [362, 455], [272, 455]], 0.3))
    det2 = pipe.process(upright)
    assert det2.obstacle and abs(det2.blob.bbox[1] - 380) <= 2


def test_a_low_contrast_box_cut_in_pieces_by_the_threshold_is_grown_whole():
    """A box about as dark as eq. 3's T (a light box, a dim corner) is cut by T into pieces; the
    nearest piece's base is a part of the box's, its bearing off (real_31_0190: 0.27 rad). The
    hysteresis grows each piece into what is nearly as dark around it: one blob, the whole base."""
    cam = load_camera_file(DEFAULT_CAMERA_FILE)
    m = CameraModel(cam)
    x0, x1, top, base = 220, 420, 250, 330
    third = (x1 - x0) // 3
    img = _floor_with(cam, ([[x0, top], [x1, top], [x1, base], [x0, base]], 0.64),
                      ([[x0 + third, top], [x1 - third, top], [x1 - third, base], [x0 + third, base]], 1.2))
    dist, lat = m.ground_point_of(0.5 * (x0 + x1 - 1), base + 0.5)
    truth = math.atan2(lat, dist)
    strict = Pipeline(cam, PipelineConfig(hysteresis=0.0)).process(img)
    assert strict.n_blobs == 2 and abs(strict.blob.bearing_rad - truth) > 0.05
    det = Pipeline(cam, PipelineConfig()).process(img)
    assert det.n_blobs == 1 and abs(det.blob.bearing_rad - truth) < 0.01
    assert abs(det.blob.bbox[0] - x0) <= 2 and abs(det.blob.bbox[0] + det.blob.bbox[2] - x1) <= 2


def test_a_dark_plank_beside_a_dark_box_is_not_grown_into():
    """The growth takes only what is about as dark as the blob: a plank a little darker than
    the floor, touching a dark box at its side, stays floor (real_43_0359: grown along it,
    12.8 % off)."""
    cam = load_camera_file(DEFAULT_CAMERA_FILE)
    img = _floor_with(cam, ([[120, 285], [250, 285], [250, 325], [120, 325]], 0.84),
                      ([[250, 260], [330, 260], [330, 330], [250, 330]], 0.3))
    det = Pipeline(cam, PipelineConfig()).process(img)
    assert det.obstacle and abs(det.blob.bbox[0] - 250) <= 2 and det.blob.bbox[2] <= 84


def test_a_grout_line_under_a_boxs_base_does_not_shorten_the_base():
    """A thin dark line along the floor just under a box joins its blob where it shows below the
    base; slanted, it makes the blob's lowest rows one end of the base only (real_31_0257:
    bearing off by 0.15 rad). The base follows the line through its lowest pixels."""
    cam = load_camera_file(DEFAULT_CAMERA_FILE)
    m = CameraModel(cam)
    x0, x1, top, base = 220, 420, 250, 330
    img = _floor_with(cam, ([[x0, top], [x1, top], [x1, base], [x0, base]], 0.3),
                      ([[100, 331], [540, 326], [540, 330], [100, 337]], 0.45))
    det = Pipeline(cam, PipelineConfig()).process(img)
    assert det.obstacle
    u_lo, u_hi = det.blob.base_u
    assert u_lo <= x0 + 3 and u_hi >= x1 - 4
    dist, lat = m.ground_point_of(0.5 * (x0 + x1 - 1), base + 0.5)
    assert abs(det.blob.bearing_rad - math.atan2(lat, dist)) < 0.01


def test_a_box_a_leg_shadow_touches_is_told_apart_from_the_robots_shadow():
    """The robot's shadow, a leg's shadow from it and a box that leg shadow reaches are one blob
    cut by the last row, rejected as the robot's shadow (its far side is soft): the box was lost
    (real_53_0267: the far box reported instead, 232 % off). Opened at a leg shadow's width, the
    box comes apart from the shadow and is the obstacle, at its own base."""
    cam = load_camera_file(DEFAULT_CAMERA_FILE)
    m = CameraModel(cam)
    floor = render(cam, Scene()).astype(np.float32)
    v = np.arange(480, dtype=np.float32)[:, None]
    shade = np.ones((480, 640), np.float32)
    shade[:, 100:540] = 1.0 - 0.55 * np.clip((v - 400.0) / 24.0, 0.0, 1.0)     # soft far side, 24 px
    leg = np.zeros((480, 640), np.uint8)
    cv2.fillPoly(leg, [np.array([[285, 330], [315, 330], [345, 420], [315, 420]], np.int32)], 1)
    shade[leg > 0] = 0.45
    shade[260:336, 260:400] = 0.3                                                 # the box, base row 335
    img = np.clip(floor * shade[..., None], 0, 255).astype(np.uint8)
    det = Pipeline(cam, PipelineConfig()).process(img)
    assert det.obstacle and not det.blob.base_cut
    assert any(r.base_cut and r.rejected.startswith("soft far side") for r in det.rejected)
    assert det.blob.distance_m == pytest.approx(m.ground_point_of(330.0, 336.0)[0], rel=0.02)
    assert abs(det.blob.bbox[0] - 260) <= 2 and abs(det.blob.bbox[0] + det.blob.bbox[2] - 400) <= 2


def test_a_turned_boxs_base_is_its_nearest_corner_though_a_line_runs_along_its_far_end():
    """A turned box's front edge is a shallow ramp in the image, down to its nearest corner; a
    grout line along the floor at its far end makes the blob's densest band of lowest pixels
    there (real_61_0119: 0.60 m for 0.51 m). The ramp, unbroken and most of the blob wide, is
    the base: the distance is its nearest corner's."""
    cam = load_camera_file(DEFAULT_CAMERA_FILE)
    m = CameraModel(cam)
    img = _floor_with(cam, ([[300, 220], [470, 220], [470, 326], [300, 300]], 0.3),
                      ([[120, 301], [345, 301], [345, 306], [120, 306]], 0.45))
    det = Pipeline(cam, PipelineConfig()).process(img)
    assert det.obstacle
    assert det.blob.distance_m == pytest.approx(m.ground_point_of(465.0, 326.0)[0], rel=0.02)

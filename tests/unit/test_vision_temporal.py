"""Temporal confirmation with ego-motion (services/vision/temporal.py), through the vision node.

Frames are drawn with the tilted pinhole (services.vision.synth) as the robot walks: a box fixed
in the world, and a dark patch fixed in the image at the bottom of the frame (as the robot's
own shadow or dirt on the lens would be), sharp enough to pass the single-frame checks.
"""

import math

import numpy as np
import pytest

from services.vision.node import VisionConfig, VisionNode
from services.vision.synth import Box, Scene, render, truth
from services.vision.temporal import APPEARED, ARTEFACT, ArtefactFilter, Pose2, TemporalConfig
from shared.camera import CameraModel, default_camera
from shared.config import ConfigError, FieldError
from shared.messages import Odometry

CAM = default_camera()
BOX_W = (1.4, 0.05)          # the box's centre in W (m); the robot starts at the origin facing +x
SIZE = (0.2, 0.2, 0.2)


def _frame(pose, patch=True, box_W=BOX_W):
    """The frame seen from body pose (x, y, yaw) in W: the box (centre `box_W`), and the
    image-fixed patch."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = box_W[0] - x, box_W[1] - y
    bx, by = c * dx + s * dy, -s * dx + c * dy            # in B
    box = Box(bx - CAM.mount_x_m, by, SIZE, -yaw)           # in G
    img = render(CAM, Scene(boxes=(box,)))
    if patch:
        img[430:, 260:380] = 25                              # fixed in the image, cut by the last row
    return img, box


def _walk(node, poses, *, odometry=True, patch=True, box_W=BOX_W):
    out = []
    for k, pose in enumerate(poses):
        t = 0.1 * k
        if odometry:
            node.on_message("odometry", Odometry(stamp=t, pose=np.array([pose[0], pose[1], 0, 0, 0, pose[2]])), t)
        img, box = _frame(pose, patch, box_W)
        (name, det), *_ = node.process_image(img, t, k)
        out.append((det, box))
    return out


def _point_blob(m: CameraModel):
    """A stand-in blob class for the filter's pure logic: a 10 px base at image point (u, v)."""
    class B:
        def __init__(self, u, v):
            self.base_u, self.v_edge, self.base_cut, self.bbox = (u - 5, u + 5), v, False, (u - 5, v - 20, 10, 20)
            self.distance_m = float(m.distance_of_row(v))
    return B


def _node(**temporal):
    return VisionNode(VisionConfig(debug_rate_hz=0.0, temporal=TemporalConfig(**temporal)), CAM)


def test_a_patch_fixed_in_the_image_is_dropped_once_the_robot_has_walked():
    node = _node()
    poses = [(0.01 * k, 0.0, 0.0) for k in range(12)]          # 1 cm a frame (0.1 m/s at 10 Hz)
    seen = _walk(node, poses)
    first, _ = seen[0]
    assert first.obstacle and first.distance_m < 0.3           # standing at first: the patch is reported
    for det, box in seen[1:]:                                  # walking: it waits, then is fixed: never
        d, b = truth(box)
        assert det.obstacle and det.distance_m == pytest.approx(d, rel=0.03)
    for det, box in seen[6:]:
        d, b = truth(box)
        assert det.obstacle and det.distance_m == pytest.approx(d, rel=0.03)
        assert det.bearing_rad == pytest.approx(b, abs=0.03)
    assert node.counts["artefacts"] >= 6


def test_a_patch_that_moves_otherwise_than_the_floor_is_not_reported_while_walking():
    """As a swinging leg's shadow: near the bottom of the frame, somewhere else every frame."""
    node = _node()
    rng = np.random.default_rng(3)
    out = []
    for k in range(12):
        t, pose = 0.1 * k, (0.01 * k, 0.0, 0.0)
        node.on_message("odometry", Odometry(stamp=t, pose=np.array([pose[0], 0, 0, 0, 0, 0])), t)
        img, box = _frame(pose, patch=False)
        u, v = int(rng.integers(40, 500)), int(rng.integers(330, 370))
        img[v:v + 90, u:u + 60] = 25                       # tall enough to pass the single-frame checks
        (_, det), *_ = node.process_image(img, t, k)
        out.append((det, box))
    for det, box in out[1:]:
        assert det.obstacle and det.distance_m == pytest.approx(truth(box)[0], rel=0.03)
    assert node.counts["unconfirmed"] + node.counts["appeared"] >= 10   # (new ones near: appeared)


def test_while_turning_on_the_spot_the_patch_is_dropped_too():
    node = _node()
    seen = _walk(node, [(0.0, 0.0, 0.02 * k) for k in range(12)])
    assert all(det.distance_m > 1.0 for det, _ in seen[6:])
    assert node.counts["artefacts"] >= 5


def test_an_unconfirmed_blob_stays_held_when_the_robot_stops():
    """Seen while walking, never where the floor would be: standing still (when nothing can be
    told) does not let it through."""
    node = _node()
    rng = np.random.default_rng(4)
    poses = [(0.01 * k, 0.0, 0.0) for k in range(6)] + [(0.05, 0.0, 0.0)] * 6
    out = []
    for k, pose in enumerate(poses):
        t = 0.1 * k
        node.on_message("odometry", Odometry(stamp=t, pose=np.array([pose[0], 0, 0, 0, 0, 0])), t)
        img, box = _frame(pose, patch=False)
        u = 200 + int(rng.integers(0, 6)) if k >= 6 else int(rng.integers(40, 500))
        img[340:430, u:u + 60] = 25
        (_, det), *_ = node.process_image(img, t, k)
        out.append(det)
    assert all(d.distance_m > 1.0 for d in out[1:])


def test_standing_still_or_without_odometry_nothing_is_dropped():
    still = _node()
    seen = _walk(still, [(0.0, 0.0, 0.0)] * 8)
    assert all(det.distance_m < 0.3 for det, _ in seen) and still.counts["artefacts"] == 0
    blind = _node()
    seen = _walk(blind, [(0.01 * k, 0.0, 0.0) for k in range(12)], odometry=False)
    assert all(det.distance_m < 0.3 for det, _ in seen) and blind.counts["artefacts"] == 0
    off = _node(enabled=False)
    seen = _walk(off, [(0.01 * k, 0.0, 0.0) for k in range(12)])
    assert all(det.distance_m < 0.3 for det, _ in seen) and off.counts["artefacts"] == 0


def test_stale_odometry_is_not_used():
    node = _node(odometry_max_age_s=0.2)
    node.on_message("odometry", Odometry(stamp=0.0, pose=np.zeros(6)), 0.0)
    assert node.pose_at(0.1) is not None and node.pose_at(0.5) is None


def test_a_box_walked_up_to_is_never_dropped():
    node = _node()
    seen = _walk(node, [(0.015 * k, 0.0, 0.0) for k in range(40)], patch=False)
    for det, box in seen:
        d, b = truth(box)
        assert det.obstacle and det.distance_m == pytest.approx(d, rel=0.03)
    assert node.counts["artefacts"] == 0


def test_filter_logic_on_image_points():
    """Pure logic: a blob whose image point stays put while a world-fixed floor point there
    would move by more than min_shift_px is dropped; one that moves as the world does is kept."""
    m = CameraModel(CAM)
    filt = ArtefactFilter(m, CAM.mount_x_m, TemporalConfig())

    B = _point_blob(m)

    X0 = 0.6
    v0 = float(m.row_of_distance(X0))
    kept_all, dropped_all = [], []
    for k in range(6):
        pose = Pose2(0.1 * k, 0.02 * k, 0.0, 0.0)
        world = B(m.cx, float(m.row_of_distance(X0 - 0.02 * k)))   # a floor point 0.6 m ahead at the start
        fixed = B(m.cx + 150.0, v0)
        kept, dropped = filt.step([world, fixed], pose.stamp, pose)
        kept_all.append(kept)
        dropped_all.append([b for b, why in dropped if why == ARTEFACT])
    assert all(any(b.base_u[0] < m.cx for b in kept) for kept in [kept_all[0]] + kept_all[2:])   # confirmed
    assert any(dropped_all) and all(b.base_u[0] > m.cx for d in dropped_all for b in d)
    assert filt.tracks[0].confirmed and not filt.tracks[0].artefact and filt.tracks[1].artefact


def test_temporal_config_rejects_bad_values():
    for kw in ({"min_shift_px": 0.0}, {"gate_px": -1.0}, {"min_shift_px": 8.0, "gate_px": 5.0},
               {"confirm_within_m": -1.0}):
        with pytest.raises((FieldError, ConfigError)):
            TemporalConfig(**kw)


def _appearing_walk(node, near_from=5, frames=14):
    """The robot walks 1 cm a frame; a dark block fixed on the floor (as the shadow of a foot in
    its stance: planted, it moves in the image as the floor does) is there from frame
    `near_from` only, its base 0.30 m ahead of the camera's ground point then: where the floor
    had been in view (and clear) the frames before. Returns the detections from then on."""
    x_appear = 0.01 * near_from
    centre_B = x_appear + CAM.mount_x_m + 0.30 + 0.06        # the block 0.12 m deep
    out = []
    for k in range(frames):
        t, x = 0.1 * k, 0.01 * k
        node.on_message("odometry", Odometry(stamp=t, pose=np.array([x, 0, 0, 0, 0, 0])), t)
        boxes = (Box(centre_B - x - CAM.mount_x_m, -0.05, (0.12, 0.12, 0.12), 0.0),) if k >= near_from else ()
        img = render(CAM, Scene(boxes=boxes))
        (_, det), *_ = node.process_image(img, t, k)
        if k >= near_from:
            out.append((det, boxes[0]))
    return out


def test_a_blob_that_appears_near_where_the_floor_was_clear_is_never_reported():
    """The cause of the low-sun scenario's false stop: a leg's (or planted foot's) shadow shows
    up 0.25 m ahead, moves as the floor does, and used to be confirmed within two frames."""
    node = _node()
    seen = _appearing_walk(node)
    for det, box in seen:
        assert truth(box)[0] < 0.35
        assert not det.obstacle
    assert node.counts["appeared"] == len(seen)
    # the same frames with the rule off: confirmed by its motion, reported (what went wrong)
    old = _node(appear_within_m=0.0)
    seen_old = _appearing_walk(old)
    assert any(det.obstacle for det, _ in seen_old[2:]) and old.counts["appeared"] == 0


def test_a_near_blob_first_seen_standing_still_or_out_of_view_before_is_reported():
    """Nothing to tell from: standing still (no motion: the floor there was not seen from
    farther), or the first frame; and a block that was out of the view before (the robot turned
    toward it) is judged by its motion as before."""
    still = _node()
    for k in range(6):
        t = 0.1 * k
        still.on_message("odometry", Odometry(stamp=t, pose=np.zeros(6)), t)
        img = render(CAM, Scene(boxes=(Box(0.36, -0.05, (0.12, 0.12, 0.12), 0.0),)))
        (_, det), *_ = still.process_image(img, t, k)
        assert det.obstacle and det.distance_m == pytest.approx(0.30, abs=0.02)
    assert still.counts["appeared"] == 0
    m = CameraModel(CAM)
    filt = ArtefactFilter(m, CAM.mount_x_m, TemporalConfig())

    B = _point_blob(m)

    # turning left on the spot 0.05 rad a frame: a floor point 0.3 m ahead, 0.25 m to the left,
    # is out of view at first and comes in from the image's left side
    p_G = np.array([0.30, 0.25, 0.0])
    reasons = []
    for k in range(10):
        yaw = 0.05 * k
        pose = Pose2(0.1 * k, 0.0, 0.0, yaw)
        c, s = math.cos(yaw), math.sin(yaw)
        bx, by = p_G[0] + CAM.mount_x_m, p_G[1]                       # in B at the start (= W)
        xb, yb = c * bx + s * by, -s * bx + c * by                     # in B now
        u, v, z = m.project(np.array([xb - CAM.mount_x_m, yb, 0.0]))
        blobs = [B(float(u), float(v))] if 0 <= float(u) < m.width else []
        kept, held = filt.step(blobs, pose.stamp, pose)
        reasons += [why for _, why in held]
    assert reasons.count(APPEARED) == 0 and any(t.confirmed for t in filt.tracks)


def test_a_box_coming_into_view_from_the_side_is_confirmed_once_it_is_whole():
    """The robot turns toward a box on its left (the box comes in across the image's left side,
    its blob cut there), then walks up to it: the cut is no floor point of the box, so the track's
    reference waits until the blob is whole, and the box is then confirmed and reported."""
    node = _node()
    turn = [(0.0, 0.0, -0.6 + 0.02 * k) for k in range(26)]           # -0.6 -> -0.1 rad: the box comes in
    walk = [(0.012 * k * math.cos(0.46), 0.012 * k * math.sin(0.46), -0.1 + 0.05 * min(k, 11))
            for k in range(1, 26)]
    seen = _walk(node, turn + walk, patch=False, box_W=(0.9, 0.45))   # 0.46 rad left of the start heading
    cut_first = [k for k, (det, _box) in enumerate(seen) if det.obstacle]
    reported_near = [det for det, _box in seen[len(turn):] if det.obstacle and det.distance_m < 0.8]
    assert reported_near, f"never reported near; reported frames {cut_first}, counts {node.counts}"
    det, box = seen[-1]
    d, _b = truth(box)
    assert det.obstacle and det.distance_m == pytest.approx(d, rel=0.03)


def test_a_box_cut_by_the_images_side_while_walked_past_is_confirmed_by_its_corner_in_view():
    """A box ahead and to the right, cut by the image's right side as the robot walks on: the
    end of its base away from the cut is a corner of the box, which moves as the floor does, so
    the box is confirmed and reported while it is near, cut all along."""
    node = _node()
    seen = _walk(node, [(0.012 * k, 0.0, 0.0) for k in range(30)], patch=False, box_W=(0.95, -0.55))
    cut = [k for k, (det, _box) in enumerate(seen) if det.obstacle and det.bbox[0] + det.bbox[2] >= CAM.width]
    assert len(cut) >= 10                                      # it was cut by the side, and seen
    near = [det for det, _box in seen[-12:] if det.distance_m is not None and det.distance_m < 0.8]
    assert near and all(det.obstacle for det in near), node.counts

"""The robust method's outline checks on drawn frames: a box's sides are steps, a floor patch's
ramp of light is not; the base is all of a straight base a pixel off the image's rows."""

from __future__ import annotations

import numpy as np
import pytest

from services.vision.pipeline import Pipeline
from shared.camera import CameraModel, default_camera

FLOOR, DARK = 180, 60
V0, V1, U0, U1 = 250, 330, 250, 390      # the drawn box: rows V0..V1-1, columns U0..U1-1


@pytest.fixture(scope="module")
def pipe():
    return Pipeline(default_camera())


def frame() -> np.ndarray:
    img = np.full((480, 640), FLOOR, np.uint8)
    img[V0:V1, U0:U1] = DARK
    return img


def test_a_box_with_sharp_sides_is_an_obstacle(pipe):
    d = pipe.process(frame())
    assert d.obstacle and not d.rejected
    assert d.blob.side_px is not None and d.blob.side_px <= 3.0
    m = CameraModel(default_camera())
    assert d.blob.distance_m == pytest.approx(float(m.distance_of_row(V1)), rel=0.01)


def test_a_patch_whose_sides_are_ramps_of_light_is_not(pipe):
    img = frame().astype(np.float64)
    # the same patch, but its left and right ends fade into the floor over 40 px (a darker
    # plank in a dim corner, a shadow on a plank): its base is still a sharp step
    ramp = np.linspace(0.0, 1.0, 40)
    img[V0:V1, U0 - 20:U0 + 20] = FLOOR + (DARK - FLOOR) * ramp
    img[V0:V1, U1 - 20:U1 + 20] = DARK + (FLOOR - DARK) * ramp
    d = pipe.process(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    assert not d.obstacle
    assert [r.rejected.split(":")[0] for r in d.rejected] == ["soft sides"]
    assert d.rejected[0].edge_px <= 3.0 and d.rejected[0].side_px > 9.0


def test_a_straight_base_a_pixel_off_the_rows_is_all_of_the_base(pipe):
    img = frame()
    img[V1, U0 + 60:U1] = DARK                   # the base's right part a row lower
    d = pipe.process(img)
    ref = pipe.process(frame())
    assert d.obstacle and d.blob.base_u == ref.blob.base_u
    assert d.blob.bearing_rad == pytest.approx(ref.blob.bearing_rad, abs=0.005)

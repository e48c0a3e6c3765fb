"""The paper profile's area-proportion distance on the sim camera's own frames.

deploy/paper_area_calibration.toml was fit (`python -m services.sim.calibrate --area-images`,
then the `hexapod vision calibrate` command it prints) to the blob areas of the paper's
pipeline. A profile that measured areas with another pipeline (the robust method, the vision
default, takes a box's part below the horizon only: about half its area at 1 m) would read the
box 50 % too far and steer into it; this checks the pairing on frames the sim renders now.
"""

from __future__ import annotations

import pytest

pytest.importorskip("pydrake")


def test_the_paper_profile_reads_the_rendered_box_distance_within_5_percent(tmp_path):
    from services.sim.calibrate import area_images
    from services.vision.calibration import load_calibration
    from services.vision.node import VisionConfig
    from services.vision.pipeline import Pipeline
    from shared.camera import default_camera
    from shared.config import apply_overrides
    from shared.frames import read_image
    from shared.profile import load_profile

    vision = apply_overrides(VisionConfig(), list(load_profile("paper")["vision"]))
    assert vision.pipeline.method == "paper" and vision.distance_source == "area"
    pipe = Pipeline(default_camera(), vision.pipeline, area_model=load_calibration(vision.calibration_file))
    for path, d in area_images(tmp_path, distances=(0.5, 1.1, 1.8)):      # not the fit's distances
        det = pipe.process(read_image(path))
        assert det.obstacle, path
        assert det.distance_area_m == pytest.approx(d, rel=0.05), (path, det.blob.area_px)

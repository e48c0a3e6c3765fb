"""The realistic image set (services/vision/realistic.py): real floors, light, the robot's shadow,
motion blur, JPEG, obstacles of many colours and contrasts; and the robust method's acceptance
on it (issue 17): detection >= 98 %, false positives <= 2 %, distance error <= 10 % on every
detection and <= 3 % median, bearing error <= 0.05 rad (unyawed nearest boxes).

`make test` holds the acceptance on a representative subset (120 boxes, 60 empty floors, its
own seed); the whole set (400 + 200, seed 17, the README's figures) is the slow test.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from services.vision import realistic
from services.vision.pipeline import Pipeline, PipelineConfig
from services.vision.synth import Box, Sample
from shared.camera import default_camera
from tests.conftest import ROOT

CAM = default_camera()
SAMPLE = ROOT / "tests" / "data" / "vision_realistic"


def _score(samples, cfg=None):
    pipe = Pipeline(CAM, cfg or PipelineConfig())
    return realistic.score([(str(i), realistic.truth_of(s), pipe.process(s.image).to_json(str(i)))
                            for i, s in enumerate(samples)])


def _assert_acceptance(sc):
    s = sc.summary()
    assert sc.positives >= 100 and sc.negatives >= 50
    assert sc.detection_rate >= 0.98, (s, sc.misses)
    assert sc.false_positive_rate <= 0.02, (s, sc.false_positive_names)
    assert s["distance_err_max_pct"] <= 10.0, (s, sc.worst[:3])
    assert s["distance_err_median_pct"] <= 3.0, s
    assert s["bearing_err_max_rad"] <= 0.05, s


@pytest.fixture(scope="module")
def subset():
    return realistic.realistic_set(CAM, n_boxes=120, n_empty=60, seed=23)


def test_the_subset_covers_what_a_real_floor_and_camera_add(subset):
    tags = [s.tags for s in subset]
    floors = {t["floor"] for t in tags}
    assert floors == set(realistic.FLOORS)
    assert sum(t["shadow"] for t in tags) >= 40
    assert sum(t["blur_px"] > 0 for t in tags) >= 60 and sum(t["jpeg"] > 0 for t in tags) >= 100
    assert {t["light"] for t in tags} == {"lamp", "gradient"}
    contrasts = [c for t in tags for c in t["contrast"]]
    assert min(contrasts) < 0.1 and sum(c >= 0.5 for c in contrasts) >= 15          # low contrast too
    assert sum(any(t["colored"]) for t in tags) >= 40
    assert sum(t["n_boxes"] == 2 for t in tags) >= 8


def test_the_set_is_reproducible_from_its_seed():
    a = realistic.realistic_set(CAM, n_boxes=2, n_empty=1, seed=5)
    b = realistic.realistic_set(CAM, n_boxes=2, n_empty=1, seed=5)
    c = realistic.realistic_set(CAM, n_boxes=2, n_empty=1, seed=6)
    assert all(np.array_equal(x.image, y.image) and x.distance_m == y.distance_m for x, y in zip(a, b))
    assert not np.array_equal(a[0].image, c[0].image)


def test_the_robust_method_meets_the_acceptance_on_the_subset(subset):
    _assert_acceptance(_score(subset))


def test_the_papers_method_does_not_on_real_floors(subset):
    """What the robust method is for: the literal pipeline takes texture, shadow and dim corners
    for obstacles."""
    sc = _score(subset, PipelineConfig(method="paper"))
    assert sc.false_positive_rate > 0.3 and sc.summary()["distance_err_median_pct"] > 10.0


@pytest.mark.slow
def test_the_robust_method_meets_the_acceptance_on_the_whole_set():
    samples = realistic.realistic_set(CAM, n_boxes=400, n_empty=200, seed=realistic.DEFAULT_SEED)
    _assert_acceptance(_score(samples))


def test_detect_and_score_on_the_committed_sample():
    """`hexapod vision detect --json` on the committed sample (JPEG), rated by `score`."""
    images = sorted(str(p) for p in SAMPLE.glob("*.jpg"))
    assert len(images) >= 8
    r = subprocess.run([sys.executable, "-m", "services.vision", "detect", *images, "--json"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = [json.loads(ln) for ln in r.stdout.splitlines() if ln.strip()]
    assert len(lines) == len(images)
    for obj in lines:
        for key in ("image", "obstacle", "area_px", "bbox", "centroid", "bearing_rad", "distance_m", "distance_area_m"):
            assert key in obj
    det = SAMPLE.parent / "_det.jsonl"
    try:
        det.write_text(r.stdout)
        s = subprocess.run([sys.executable, "-m", "services.vision.realistic", "score", str(SAMPLE / "truth.json"),
                            str(det)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    finally:
        det.unlink(missing_ok=True)
    assert s.returncode == 0, s.stderr
    out = json.loads(s.stdout)
    assert out["images"] == len(images) and out["detection_pct"] == 100.0 and out["false_positive_pct"] == 0.0
    assert out["distance_err_max_pct"] <= 10.0 and out["bearing_err_max_rad"] <= 0.05


def test_write_and_score_from_the_command_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "services.vision.realistic", "write", str(tmp_path), "--boxes", "2",
                        "--empty", "1", "--seed", "3"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["seed"] == 3 and len(truth["images"]) == 3 and len(list(tmp_path.glob("*.png"))) == 3
    bad = subprocess.run([sys.executable, "-m", "services.vision.realistic", "score", str(tmp_path / "nope.json"),
                          str(tmp_path / "x.jsonl")], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "nope.json" in bad.stderr


def test_rendered_scores_each_set_with_both_methods(monkeypatch):
    """`realistic rendered` (the README's rendered-set rows), on a small stand-in for the sets."""
    from services.vision import synth

    monkeypatch.setattr(synth, "rendered_sets", lambda cam: {"small": (cam, 3, 1, 11)})
    rows = realistic.rendered(CAM)
    assert [(n, m) for n, m, _ in rows] == [("small", "robust"), ("small", "paper")]
    for _, _, r in rows:
        assert r["images"] == 4 * len(synth.NOISES) and r["positives"] == 3 * len(synth.NOISES)
        assert r["detection_pct"] == 100.0 and r["false_positive_pct"] == 0.0 and r["distance_err_max_pct"] <= 10.0
    lines = realistic.rendered_table(rows).splitlines()
    assert len(lines) == 2 and lines[0].startswith("| small | robust | 12 | 100.0 | 0.0 |")


def test_two_boxes_equally_near_are_both_the_nearest():
    """Two boxes within TIE_SHARE of one distance (real_53_0271: 1.898 and 1.912 m): reporting
    either is right, and it is rated against the one it is; a box farther than that is not."""
    t = {"distance_m": 1.90, "bearing_rad": -0.40, "yawed": False, "tied": [[1.91, 0.27, False]]}
    det = {"obstacle": True, "distance_m": 1.905, "bearing_rad": 0.271}
    sc = realistic.score([("a", t, det)])
    assert sc.bearing_errors == [pytest.approx(0.001)] and sc.distance_errors == [pytest.approx(0.005 / 1.91)]
    untied = realistic.score([("a", {k: v for k, v in t.items() if k != "tied"}, det)])
    assert untied.bearing_errors == [pytest.approx(0.671)]
    near, tied, far = Box(1.0, 0.3, (0.2, 0.2, 0.2)), Box(1.015, -0.3, (0.2, 0.2, 0.2)), Box(1.2, 0.0, (0.2, 0.2, 0.2))
    d0, b0 = realistic.synth.truth(near)
    s = Sample(image=np.zeros((2, 2, 3), np.uint8), boxes=(near, tied, far), noise="none", distance_m=d0,
               bearing_rad=b0)
    truth = realistic.truth_of(s)
    assert [round(x[0], 3) for x in truth["tied"]] == [round(realistic.synth.truth(tied)[0], 3)]

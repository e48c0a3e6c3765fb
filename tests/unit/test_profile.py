"""Profiles (shared/profile.py): named sets of --set overrides for several services."""

from __future__ import annotations

from pathlib import Path

import pytest

from shared.config import ConfigError, apply_overrides
from shared.profile import PROFILE_DIR, load_profile, profile_path


def test_the_paper_profile_is_shipped_and_its_overrides_apply_to_each_services_config():
    from services.planner.config import PlannerConfig
    from services.sim.config import SimConfig
    from services.vision.node import VisionConfig

    prof = load_profile("paper")
    assert set(prof) == {"sim", "planner", "vision"}
    sim = apply_overrides(SimConfig(), list(prof["sim"]))
    planner = apply_overrides(PlannerConfig(), list(prof["planner"]))
    vision = apply_overrides(VisionConfig(), list(prof["vision"]))
    assert sim.servo.controller == "fuzzy_pid"
    assert planner.image_period_s == 3.0 and planner.distance_source == "area"
    assert vision.pipeline.select == "largest" and vision.distance_source == "area"
    assert vision.pipeline.method == "paper"          # the pipeline the area calibration was fit with
    assert Path(vision.calibration_file).is_absolute() and Path(vision.calibration_file).is_file()


def test_values_round_trip_and_file_paths_resolve_against_the_profile(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('[planner]\nimage_period_s = 2.5\nanswer_sightings = false\ngait = "ripple"\n'
                 '"detour.grid_m" = 0.05\n[vision]\ncalibration_file = "cal.toml"\n')
    prof = load_profile(str(f))
    assert prof["planner"] == ("image_period_s=2.5", "answer_sightings=false", 'gait="ripple"', "detour.grid_m=0.05")
    assert prof["vision"] == (f'calibration_file="{tmp_path / "cal.toml"}"',)
    assert profile_path("paper") == PROFILE_DIR / "paper.toml"


@pytest.mark.parametrize("text, field", [("[nav]\nx = 1\n", "nav"), ("planner = 3\n", "planner"),
                                         ("[planner.detour]\ngrid_m = 0.05\n", "planner.detour"),
                                         ("[planner\n", "-")])
def test_a_bad_profile_names_the_file_and_the_field(tmp_path, text, field):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_profile(str(f))
    assert str(f) in str(e.value) and field in str(e.value)


def test_an_unknown_profile_lists_the_shipped_ones():
    with pytest.raises(ConfigError) as e:
        load_profile("nope")
    assert "nope.toml" in str(e.value) and "paper" in str(e.value)

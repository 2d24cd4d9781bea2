"""Validators of the validate and curriculum config sections: bad values fail at load."""

from __future__ import annotations

import pytest

from pipeline.config import THRESHOLD_FIGURES, load_config
from pipeline.errors import ConfigError


@pytest.mark.parametrize("value", [500, -1, 100.5])
def test_airport_threshold_outside_0_100_is_refused(value: float) -> None:
    with pytest.raises(ConfigError, match=rf"LFPO\.delta_mean = {value:g}: expected a "
                                          r"percentage in \[0, 100\]"):
        load_config(overrides=[f"validate.airport_thresholds={{LFPO: {{delta_mean: {value}}}}}"])


def test_airport_thresholds_at_the_bounds_and_null_are_kept() -> None:
    cfg = load_config(overrides=[
        "validate.airport_thresholds={lfpo: {delta_mean: 100, success_rate: 0, delta_min: null}}"])
    assert cfg.validate.minimums("LFPO") == {
        "delta_mean": 100, "delta_min": None, "success_rate": 0, "exact_match_rate": None,
        "cost_ratio_mean": 98.0}


def test_unknown_airport_figure_names_the_allowed_ones() -> None:
    with pytest.raises(ConfigError, match=r"unknown figure\(s\) \['delta_man'\]") as info:
        load_config(overrides=["validate.airport_thresholds={LFPO: {delta_man: 99}}"])
    assert f"allowed: {', '.join(THRESHOLD_FIGURES)}" in str(info.value)


@pytest.mark.parametrize("kind", ["linear", "exponential", "performance"])
def test_alpha_rising_from_start_to_end_is_refused(kind: str) -> None:
    with pytest.raises(ConfigError, match=r"curriculum: .*alpha_start 1 < alpha_end 3: "
                                          r"alpha decreases from start to end"):
        load_config(overrides=[f"curriculum.kind={kind}", "curriculum.alpha_start=1",
                               "curriculum.alpha_end=3"])


def test_constant_curriculum_ignores_alpha_end_and_equal_alphas_pass() -> None:
    constant = load_config(overrides=["curriculum.kind=constant", "curriculum.alpha_start=1",
                                      "curriculum.alpha_end=3"])
    assert constant.curriculum.alpha_start == 1
    flat = load_config(overrides=["curriculum.kind=linear", "curriculum.alpha_start=2",
                                  "curriculum.alpha_end=2"])
    assert flat.curriculum.alpha_end == 2

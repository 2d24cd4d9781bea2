"""Config loading: defaults, files, overrides, and loud failures on typos."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from pipeline.config import Config, load_config, to_yaml
from pipeline.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]


def test_file_then_overrides(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("route:\n  max_turn_deg: 80\n  turn_speed_kt: 8\n")
    cfg = load_config(path, ["route.turn_speed_kt=12"])
    assert cfg.route.max_turn_deg == 80 and cfg.route.turn_speed_kt == 12
    assert cfg.route.straight_speed_kt == 30  # default kept


def test_typo_names_file_key_path_and_allowed_keys(tmp_path: Path) -> None:
    path = tmp_path / "typo.yaml"
    path.write_text("route:\n  max_trun_deg: 80\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert str(path) in message and "route.max_trun_deg" in message
    assert "did you mean 'max_turn_deg'" in message and "turn_speed_kt" in message


def test_unknown_section_and_bad_value_are_refused() -> None:
    with pytest.raises(ConfigError, match=r"unknown key 'rout'"):
        load_config(overrides=["rout.max_turn_deg=1"])
    with pytest.raises(ConfigError, match=r"route\.max_turn_deg: Input should be less than"):
        load_config(overrides=["route.max_turn_deg=200"])
    with pytest.raises(ConfigError, match=r"section\.key=value"):
        load_config(overrides=["max_turn_deg"])


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("route: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(bad)


def test_yaml_round_trip_of_defaults() -> None:
    text = to_yaml(Config())
    assert Config.model_validate(yaml.safe_load(text)) == Config()


def test_default_yaml_is_current() -> None:
    """configs/default.yaml is generated: run `make configs` after changing pipeline/config.py."""
    assert (REPO / "configs" / "default.yaml").read_text() == to_yaml(Config())


@pytest.mark.parametrize("path", sorted((REPO / "configs").glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_configs_load(path: Path) -> None:
    load_config(path)


def test_a_bad_override_is_blamed_on_set_not_the_file(tmp_path: Path) -> None:
    path = tmp_path / "ok.yaml"
    path.write_text("route:\n  max_turn_deg: 80\n")
    with pytest.raises(ConfigError, match=r"^--set: route\.turn_speed_kt"):
        load_config(path, ["route.turn_speed_kt=-1"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("route:\n  turn_speed_kt: -1\n")
    with pytest.raises(ConfigError, match=rf"^{bad}: route\.turn_speed_kt"):
        load_config(bad, ["route.max_turn_deg=80"])


def test_yaml_syntax_error_is_one_line_with_its_position(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("route:\n  max_turn_deg: [80\n")
    with pytest.raises(ConfigError) as info:
        load_config(bad)
    assert "\n" not in str(info.value) and "line 3" in str(info.value)


def test_negative_seeds_are_config_errors() -> None:
    for key in ("train.seed", "validate.seed", "simulate.seed"):
        with pytest.raises(ConfigError, match=rf"{key}: Input should be greater than or equal"):
            load_config(overrides=[f"{key}=-1"])

"""Config loading: defaults, files, overrides, and loud failures on typos."""

from __future__ import annotations

import functools
import operator
from pathlib import Path
from typing import Any

import pytest
import yaml
from torch import nn

from pipeline.config import Config, load_config, to_yaml
from pipeline.errors import ConfigError
from pipeline.rl.models import make_networks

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


Leaf = tuple[tuple[str, ...], Any]


def _leaves(tree: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[Leaf]:
    """Every ``(key path, value)`` leaf of a YAML mapping."""
    out: list[Leaf] = []
    for key, value in tree.items():
        if isinstance(value, dict) and value:
            out += _leaves(value, (*prefix, key))
        else:
            out.append(((*prefix, key), value))
    return out


def _widths(net: nn.Module) -> list[int]:
    """Layer widths of a stack of Linear layers: inputs of the first, then each output."""
    layers = [m for m in net.modules() if isinstance(m, nn.Linear)]
    return [layers[0].in_features, *(m.out_features for m in layers)]


@pytest.mark.parametrize("path", sorted((REPO / "configs").glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_configs_load_with_every_key_applied(path: Path) -> None:
    """Each key written in the file reaches the config with the file's value."""
    loaded = load_config(path).model_dump(mode="json")
    leaves = _leaves(yaml.safe_load(path.read_text()))
    assert leaves
    for keys, value in leaves:
        got = functools.reduce(operator.getitem, keys, loaded)
        assert got == value, f"{path.name}: {'.'.join(keys)} is {got!r}, the file says {value!r}"


def test_paper_yaml_is_the_papers_agent() -> None:
    """configs/paper.yaml: the 5-15-5 actor / 5-15-1 critic, Adam lr 4e-5, 600 000 steps."""
    cfg = load_config(REPO / "configs" / "paper.yaml")
    actor, critic = make_networks(cfg.model, cfg.env.n_max)
    assert _widths(actor) == [5, 15, 5] and _widths(critic) == [5, 15, 1]
    assert cfg.optim.lr_actor == cfg.optim.lr_critic == pytest.approx(4e-5, rel=0)
    assert cfg.collector.total_frames == 600_000 and cfg.collector.frames_per_batch == 12_000
    assert cfg.env.masked is False  # paper mode: an invalid slot is penalised, not masked
    assert (cfg.curriculum.kind, cfg.curriculum.alpha_start, cfg.curriculum.alpha_end) == \
        ("linear", 10.0, 1.0)
    assert cfg.env.airports == ["LFPO"]


def test_ppo_yaml_is_the_fast_masked_scorer() -> None:
    cfg = load_config(REPO / "configs" / "ppo.yaml")
    assert cfg.model.kind == "candidate_scorer" and cfg.env.masked is True
    assert cfg.optim.lr_actor == cfg.optim.lr_critic == pytest.approx(3e-3, rel=0)
    assert (cfg.collector.frames_per_batch, cfg.collector.total_frames) == (16_384, 327_680)
    assert cfg.train.stop_at_eval_delta == 99.9
    assert cfg.env.airports == ["LFPO"]


def test_multi_yaml_is_the_studys_five_aircraft_with_ppo_yamls_ppo() -> None:
    """configs/multi.yaml: 5 aircraft sharing the latest policy, PPO as configs/ppo.yaml."""
    multi = load_config(REPO / "configs" / "multi.yaml")
    ppo = load_config(REPO / "configs" / "ppo.yaml")
    assert (multi.multi.policy, multi.multi.n_agents, multi.multi.alpha) == ("latest", 5, 1.0)
    assert (multi.multi.num_envs, multi.multi.total_frames) == (64, 120_000)
    assert (multi.simulate.n_aircraft, multi.simulate.horizon_s) == (5, 0.0)
    assert multi.loss == ppo.loss and multi.optim == ppo.optim
    assert multi.collector.frames_per_batch == ppo.collector.frames_per_batch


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

"""Bad configuration is refused with the field named; the scenario registry is complete."""

import math

import pytest
import torch

from swarmdeck.config import field_types, json_schema, parse_assignment
from swarmdeck.env import SCENARIOS, EnvConfig, make, scenario_config
from swarmdeck.env.dynamics import obs_dim


@pytest.mark.parametrize(
    ("overrides", "field", "allowed"),
    [
        ({"n_uavs": 0}, "n_uavs", "[1, 64]"),
        ({"n_uavs": 65}, "n_uavs", "[1, 64]"),
        ({"n_uavs": 10**9}, "n_uavs", "[1, 64]"),
        ({"n_uavs": 2.5}, "n_uavs", "integer"),
        ({"n_uavs": "3"}, "n_uavs", "integer"),
        ({"n_uavs": True}, "n_uavs", "integer"),
        ({"n_threats": -1}, "n_threats", "[0, 64]"),
        ({"uav_radius": -0.05}, "uav_radius", "[0.001, 1.0]"),
        ({"threat_radius": float("nan")}, "threat_radius", "finite"),
        ({"sensing_range": float("inf")}, "sensing_range", "finite"),
        ({"max_steps": 0}, "max_steps", "[1, 100000]"),
        ({"target_turn_prob": 1.5}, "target_turn_prob", "[0.0, 1.0]"),
        ({"target_evasive": 1}, "target_evasive", "boolean"),
        ({"target_max_speed": 0.02}, "target_max_speed", "uav_max_speed"),
        ({"target_min_speed": 0.015}, "target_min_speed", "target_max_speed"),
    ],
)
def test_bad_value_names_the_field_and_range(
    overrides: dict[str, object], field: str, allowed: str
) -> None:
    with pytest.raises(ValueError, match=field) as err:
        scenario_config("3a2o", **overrides)
    assert allowed in str(err.value)


def test_unknown_field_is_an_error() -> None:
    with pytest.raises(ValueError, match=r"unknown field.*n_drones"):
        make("3a2o", n_drones=3)


def test_unknown_scenario_is_an_error() -> None:
    with pytest.raises(ValueError, match=r"scenario.*4a4o"):
        make("4a4o")


@pytest.mark.parametrize("n_envs", [0, 65537, -3, 2.0, True])
def test_n_envs_out_of_range(n_envs: object) -> None:
    with pytest.raises(ValueError, match=r"n_envs.*\[1, 65536\]"):
        make("3a2o", n_envs=n_envs)  # type: ignore[arg-type]


def test_integers_become_floats_but_nothing_is_clamped() -> None:
    config = scenario_config("3a2o", sensing_range=1)
    assert isinstance(config.sensing_range, float)
    assert config.sensing_range == 1.0


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_scenario_builds_and_steps(name: str) -> None:
    expected = SCENARIOS[name]
    env = make(name, n_envs=3, seed=0)
    assert (env.n_uavs, env.n_targets, env.n_threats) == (
        expected["n_uavs"],
        expected["n_targets"],
        expected["n_threats"],
    )
    assert env.n_uavs == env.n_targets  # one UAV per target
    out = env.step(torch.zeros(3, env.n_uavs, 2))
    assert out.obs.shape == (3, env.n_uavs, obs_dim(env.config))
    assert torch.isfinite(out.obs).all()
    assert out.reward.shape == (3, env.n_uavs)


def test_scenario_names_encode_targets_and_obstacles() -> None:
    for name, fields in SCENARIOS.items():
        targets, obstacles = name.rstrip("o").split("a")
        assert int(targets) == fields["n_targets"]
        assert int(obstacles) == fields["n_threats"]


def test_json_schema_has_bounds_and_descriptions() -> None:
    schema = json_schema(EnvConfig)
    assert schema["additionalProperties"] is False
    n_uavs = schema["properties"]["n_uavs"]
    assert (n_uavs["type"], n_uavs["minimum"], n_uavs["maximum"]) == ("integer", 1, 64)
    assert all(prop["description"] for prop in schema["properties"].values())
    assert schema["properties"]["uav_max_speed"]["default"] == pytest.approx(0.02)


def test_parse_assignment_uses_the_declared_type() -> None:
    types = field_types(EnvConfig)
    assert parse_assignment("n_uavs=5", types) == ("n_uavs", 5)
    assert parse_assignment("sensing_range=0.25", types) == ("sensing_range", 0.25)
    assert parse_assignment("target_evasive=true", types) == ("target_evasive", True)
    with pytest.raises(ValueError, match=r"n_uavs.*integer"):
        parse_assignment("n_uavs=five", types)
    with pytest.raises(ValueError, match="unknown field 'speed'"):
        parse_assignment("speed=1", types)


def test_paper_constants_are_the_defaults() -> None:
    config = EnvConfig()
    assert (config.uav_radius, config.target_radius, config.threat_radius) == (0.05, 0.07, 0.09)
    assert config.uav_max_speed == 0.02
    assert config.target_max_speed < config.uav_max_speed  # eq. (5)
    assert config.capture_radius == pytest.approx(0.12)
    assert config.uav_max_turn_rate == pytest.approx(math.pi / 4)

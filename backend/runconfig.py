"""Validate a run's config against swarmdeck's own field declarations (torch-free).

The same ``spec`` metadata that checks ``swarmdeck train --set`` checks the API: each field's
type and bounds, then the whole config (cross-field rules), then a cost admission. A failure
is a :class:`ConfigError` whose ``loc`` names the field, rendered as FastAPI's 422 shape.
"""

import dataclasses
import re
from dataclasses import asdict
from typing import Any

from swarmdeck.algos import CONFIGS, learner_config
from swarmdeck.algos.configs import check_pairing
from swarmdeck.config import check_value, field_types, json_schema
from swarmdeck.env.config import SCENARIOS, EnvConfig, scenario_config

ALGOS = tuple(CONFIGS)


class ConfigError(ValueError):
    """A bad value, with where it sits in the request body."""

    def __init__(self, loc: tuple[str | int, ...], message: str) -> None:
        super().__init__(message)
        self.loc = loc
        self.message = message

    def detail(self) -> list[dict[str, Any]]:
        return [{"loc": ["body", *self.loc], "msg": self.message, "type": "value_error"}]


_FIELD_PREFIX = re.compile(r"^(?:\w+\.)?(\w+):")


def resolve(
    algo: str, scenario: str, config: dict[str, Any], max_cost: float, where: tuple[str, ...] = ()
) -> tuple[dict[str, Any], int]:
    """The full resolved config (algorithm and environment) and the episode budget."""
    if algo not in CONFIGS:
        raise ConfigError(
            (*where, "algo"), f"unknown algorithm {algo!r}; known: {', '.join(ALGOS)}"
        )
    if scenario not in SCENARIOS:
        raise ConfigError(
            (*where, "scenario"), f"unknown scenario {scenario!r}; known: {', '.join(SCENARIOS)}"
        )
    cls = CONFIGS[algo]
    owners: dict[str, tuple[str, type, Any]] = {}
    for owner in (EnvConfig, cls):
        types = field_types(owner)
        for f in dataclasses.fields(owner):
            owners[f.name] = (owner.__name__, types[f.name], f.metadata)
    for name, value in config.items():
        if name not in owners:
            raise ConfigError(
                (*where, "config", name), f"unknown field {name!r} for {algo} or the environment"
            )
        owner_name, kind, meta = owners[name]
        try:
            check_value(owner_name, name, kind, meta, value)
        except ValueError as error:
            raise ConfigError((*where, "config", name), str(error)) from None
    try:
        algo_config, env_overrides = learner_config(algo, config)
        env_config = scenario_config(scenario, **{**env_overrides, **algo_config.env_overrides()})
        check_pairing(algo_config, env_config)
    except ValueError as error:
        # "Owner.field: ..." (a field's own check) or "field: ..." (a rule across fields).
        match = _FIELD_PREFIX.match(str(error))
        named = match is not None and match.group(1) in owners
        loc = (*where, "config", match.group(1)) if match and named else (*where, "config")
        raise ConfigError(loc, str(error)) from None
    cost = float(algo_config.episodes) * env_config.max_steps * env_config.n_uavs
    if cost > max_cost:
        raise ConfigError(
            (*where, "config", "episodes"),
            f"run cost {cost:.3g} agent-steps (episodes x max_steps x n_uavs) is over the "
            f"server's quota of {max_cost:.3g}",
        )
    resolved = {"algo": asdict(algo_config), "env": asdict(env_config)}
    return resolved, algo_config.episodes


def schemas() -> dict[str, Any]:
    """JSON schemas of every algorithm's config and the environment's, with the scenarios."""
    return {
        "algos": {name: json_schema(cls) for name, cls in CONFIGS.items()},
        "env": json_schema(EnvConfig),
        "scenarios": {name: dict(sizes) for name, sizes in SCENARIOS.items()},
    }

"""Recorded runs judged again under other environment fields (``reproduce --eval-set``) or
on fresh episodes (``--eval-fresh``).

A record's own evaluation is made as its run was trained. Some questions need another: a
policy trained with the threat shield, flown without it (``threat_shield=false``), is the
policy alone; and a policy that enters a zone 0.03 times an episode does so about 6 times in
200 episodes, too few to rank it against another 0.01 apart, where 1,000 fresh episodes can.
Such evaluations go into the record's ``evals``, named by ``Reevaluation.key``, made on the
record's own evaluation seeds or on fresh ones, so that the report and ``swarmdeck summary``
can show them beside the first. A run recorded before the evaluation was asked for is
evaluated from its checkpoint, if the one under ``--out`` is still the recorded run's.
"""

import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from swarmdeck.config import field_types, parse_assignment, with_overrides
from swarmdeck.env.config import EnvConfig
from swarmdeck.evaluate import evaluate
from swarmdeck.records import (
    Reevaluation,
    Unit,
    configs_stand,
    evaluation,
    machine,
    write_record,
)
from swarmdeck.train import CHECKPOINT


def parse_eval_set(pairs: list[str]) -> dict[str, Any]:
    """``--eval-set`` assignments as fields; only environment fields can be set."""
    types = field_types(EnvConfig)
    fields: dict[str, Any] = {}
    for pair in pairs:
        try:
            name, value = parse_assignment(pair, types)
        except ValueError as error:
            raise ValueError(f"eval-set: {error} (environment fields only)") from None
        fields[name] = value
    return fields


def is_checkpoint_of(folder: Path, spec: dict[str, Any]) -> bool:
    """Whether the run folder holds the finished run a (current) record's ``spec`` names:
    the config.json training writes for it, and a checkpoint at the record's budget. As with
    records (``configs_stand``), a config field added since the run was trained is not held
    against it."""
    config_file, weights = folder / "config.json", folder / CHECKPOINT
    if not config_file.exists() or not weights.exists():
        return False
    unit = Unit.of(spec)
    algo, config, env = unit.resolved()
    expected = {
        "algo": algo,
        "scenario": unit.scenario,
        "seed": unit.seed,
        "algo_config": asdict(config),
        "env_config": asdict(with_overrides(env, config.env_overrides())),  # as it flew
    }
    written, wanted = json.loads(config_file.read_text()), json.loads(json.dumps(expected))
    configs = ("algo_config", "env_config")
    if {k: v for k, v in written.items() if k not in configs} != {
        k: v for k, v in wanted.items() if k not in configs
    }:
        return False
    if not configs_stand({p: written.get(p, {}) for p in configs}, {p: wanted[p] for p in configs}):
        return False
    state = torch.load(weights, map_location="cpu", weights_only=True, mmap=True)
    return bool(int(state["episodes"]) == unit.episodes)


def evaluate_run(unit: Unit, folder: Path, again: Reevaluation) -> dict[str, Any]:
    """A run's evaluation ``again``, naming the machine it was made on (its decision
    latency's)."""
    report = evaluate(
        again.episodes(unit.eval_episodes),
        checkpoint=folder,
        seed=again.seed(unit.seed),
        overrides=again.fields,
    )
    return {**report, "machine": machine()}


def complete(
    collected: dict[str, dict[str, list[dict[str, Any]]]],
    again: Reevaluation,
    out: Path,
    records: Path,
) -> int:
    """Give every collected learner record its evaluation ``again``, from its checkpoint
    under ``out``, and write it; returns how many were added. A record whose checkpoint is
    gone keeps what it has, and is named."""
    key, added, gone = again.key, 0, []
    for by_method in collected.values():
        for recs in by_method.values():
            for record in recs:
                if evaluation(record, key) is not None:
                    continue
                unit = Unit.of(record["spec"])
                folder = unit.folder(out)
                if not is_checkpoint_of(folder, record["spec"]):
                    gone.append(f"{unit.scenario} {unit.method} seed {unit.seed}")
                    continue
                record.setdefault("evals", {})[key] = evaluate_run(unit, folder, again)
                write_record(unit, record, records)
                added += 1
    if gone:
        print(
            f"reproduce: no evaluation with {key} for {', '.join(gone)}: the checkpoint under "
            f"{out} is gone or is another run's; those seeds are left out of that table",
            file=sys.stderr,
        )
    return added

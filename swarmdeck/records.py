"""Records: what a finished training run of the paper's grid leaves, and which runs they
stand for.

A *unit* is one run of the grid (scenario, method, seed, budget, settings). A finished unit
leaves a *record*: one JSON file (``<records>/<scenario>/<method>/seed<k>.json``) with its
spec, its evaluation, its training curves, one recorded episode and the machine it ran on;
and, under ``evals``, any evaluations under other environment fields or on fresh episodes
(``reproduce --eval-set``, ``--eval-fresh``: e.g. a policy trained with the shield, judged
without it; or every run on 1,000 new episodes).
Records are small enough to commit, and a unit whose record stands for it is never trained
again. The classical planner's evaluations beside the grid are recorded likewise
(``PlannerUnit``), so that a report's latencies each come from where they were measured. The
spec holds the run's configs with every default filled in, so a record made before a default
changed stands for nothing: ``collect`` reports it as stale and leaves it out.
``swarmdeck.reproduce`` trains the units and writes the report from the records;
``swarmdeck.scheduler`` runs units side by side.
"""

import json
import os
import platform
import sys
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from swarmdeck.algos import learner_config
from swarmdeck.algos.configs import ClassicalConfig, MaddpgConfig
from swarmdeck.env.config import SCENARIOS, EnvConfig, scenario_config

# Learned methods: name -> (algorithm, overrides). "maddpg+local" is the reward ablation:
# MADDPG given CMD-MADDPG's global+local reward, to tell the reward's share of any gain from
# the memory driver's and the delta critic's.
METHODS: dict[str, tuple[str, dict[str, Any]]] = {
    "maddpg": ("maddpg", {}),
    "cmd-maddpg": ("cmd-maddpg", {}),
    "maddpg+local": ("maddpg", {"reward_mode": "global+local"}),
}
#: Episodes per point of the recorded training curves (the plots' 100-episode means).
CURVE_BLOCK = 100
#: 2: the spec holds the run's full configs (1 held only the overrides).
RECORD_VERSION = 2
#: The paper's grid: every scenario and method over these seeds (the default of --seeds).
PAPER_SEEDS = (0, 1, 2, 3, 4)


class Planner(NamedTuple):
    """One of the classical planner's rows: the folder of its records, and its fields."""

    folder: str
    fields: dict[str, Any]


#: The classical planner's rows. With incomplete information it sees what the learners see;
#: kept to the environment's assignment as well, it chases the target each UAV observes as
#: its own and whose distance the reward counts, where its default re-plans the matching.
PLANNERS: dict[str, Planner] = {
    "classical (full information)": Planner("classical-full", {"full_information": True}),
    "classical (incomplete information)": Planner(
        "classical-incomplete", {"full_information": False}
    ),
    "classical (environment's assignment)": Planner(
        "classical-env-assignment", {"full_information": False, "assignment": "env"}
    ),
}
#: The paper's budget (Table 1): training episodes per run; and our evaluation episodes.
TABLE1_EPISODES = 20_000
EVAL_EPISODES = 200
#: A run's evaluation seed is its seed plus EVAL_SEED; evaluated again on fresh episodes
#: (``reproduce --eval-fresh``), its seed plus FRESH_SEED.
EVAL_SEED = 10_000
FRESH_SEED = 20_000


@dataclass
class Unit:
    """One training run of the grid: what it trains, and under which budget."""

    scenario: str
    method: str
    seed: int
    episodes: int
    eval_episodes: int
    overrides: dict[str, Any] = field(default_factory=dict)

    def resolved(self) -> tuple[str, MaddpgConfig, EnvConfig]:
        """The algorithm's name and the run's two configs, every default filled in."""
        algo, extra = METHODS[self.method]
        overrides = {**self.overrides, **extra, "episodes": self.episodes}
        config, env_overrides = learner_config(algo, overrides)
        return algo, config, scenario_config(self.scenario, **env_overrides)

    def configs(self) -> dict[str, Any]:
        """The run's configs as plain data, so that a record made before a default changed
        no longer stands for the run."""
        _, config, env = self.resolved()
        return {"algo": asdict(config), "env": asdict(env)}

    def spec(self) -> dict[str, Any]:
        """What a record must match to stand for this run."""
        return {"version": RECORD_VERSION, **asdict(self), "configs": self.configs()}

    @classmethod
    def of(cls, spec: dict[str, Any]) -> "Unit":
        """The unit a record's spec names (its configs are recomputed, not read)."""
        return cls(
            spec["scenario"],
            spec["method"],
            spec["seed"],
            spec["episodes"],
            spec["eval_episodes"],
            spec["overrides"],
        )

    def folder(self, out: Path) -> Path:
        """Where the run's checkpoint and metrics live while it trains."""
        return out / self.scenario / self.method / f"seed{self.seed}"

    def record_path(self, records: Path) -> Path:
        return records / self.scenario / self.method / f"seed{self.seed}.json"


def stands_for(recorded: dict[str, Any], unit: "Unit | PlannerUnit") -> bool:
    """Whether a record's spec stands for ``unit``: the same unit, and every config field the
    record names at the value the unit resolves it to now. A field added since the record was
    made is not held against it: a new field's default keeps the earlier behaviour (the rule
    for adding one, README). A field removed since, or any value changed, is."""
    current = unit.spec()
    if {k: v for k, v in recorded.items() if k != "configs"} != {
        k: v for k, v in current.items() if k != "configs"
    }:
        return False
    return configs_stand(recorded.get("configs", {}), current["configs"])


def configs_stand(recorded: dict[str, Any], current: dict[str, Any]) -> bool:
    """Whether configs written for a run (part name -> fields) still describe it now: the
    same parts, and every field written at its current value. A field added since is not
    held against the run (its default keeps the earlier behaviour); a removed one is."""
    return set(recorded) == set(current) and all(
        recorded[part].items() <= current[part].items() for part in recorded
    )


def is_current(spec: dict[str, Any]) -> bool:
    """Whether a record's spec still stands for the run (or the planner's evaluation) it
    names: a record made under other defaults, or naming a field that no longer exists, does
    not."""
    try:
        unit = PlannerUnit.of(spec) if spec.get("name") in PLANNERS else Unit.of(spec)
        return stands_for(spec, unit)
    except (ValueError, KeyError, TypeError):  # a removed field, a value out of bounds
        return False


@dataclass
class PlannerUnit:
    """One evaluation of the classical planner beside a grid's seed: nothing is trained, but
    the evaluation is recorded once, with the machine that made it, as a learner's is; so a
    report's decision latencies each come from where they were measured, and writing a
    report again evaluates only what has no record."""

    scenario: str
    name: str  # a key of PLANNERS
    seed: int
    eval_episodes: int
    overrides: dict[str, Any] = field(default_factory=dict)  # environment fields only

    def configs(self) -> dict[str, Any]:
        planner = ClassicalConfig(**PLANNERS[self.name].fields)
        env = scenario_config(self.scenario, **self.overrides)
        return {"planner": asdict(planner), "env": asdict(env)}

    def spec(self) -> dict[str, Any]:
        return {"version": RECORD_VERSION, **asdict(self), "configs": self.configs()}

    @classmethod
    def of(cls, spec: dict[str, Any]) -> "PlannerUnit":
        """The evaluation a planner record's spec names (its configs are recomputed)."""
        return cls(
            spec["scenario"], spec["name"], spec["seed"], spec["eval_episodes"], spec["overrides"]
        )

    def record_path(self, records: Path) -> Path:
        return records / self.scenario / PLANNERS[self.name].folder / f"seed{self.seed}.json"


@dataclass(frozen=True)
class Reevaluation:
    """A second evaluation of every run and of the planner (``reproduce --eval-set`` and
    ``--eval-fresh``): under other environment ``fields``, and on the record's own evaluation
    episodes, or with ``fresh`` > 0 on that many others (seeded FRESH_SEED + the run's seed,
    where its own evaluation is seeded EVAL_SEED + the seed)."""

    fields: dict[str, Any] = field(default_factory=dict)
    fresh: int = 0

    def __bool__(self) -> bool:
        return bool(self.fields) or self.fresh > 0

    @property
    def key(self) -> str:
        """Its name in a record's ``evals``: the assignments in name order, then the fresh
        episodes, e.g. ``threat_shield=false`` or ``threat_shield=false, 1000 fresh episodes``."""
        parts = [f"{k}={json.dumps(v)}" for k, v in sorted(self.fields.items())]
        if self.fresh:
            parts.append(f"{self.fresh} fresh episodes")
        return ", ".join(parts)

    def episodes(self, own: int) -> int:
        """The episodes it flies, for a record evaluated on ``own``."""
        return self.fresh or own

    def seed(self, run_seed: int) -> int:
        """The evaluation seed it flies for the run of ``run_seed``."""
        return (FRESH_SEED if self.fresh else EVAL_SEED) + run_seed


def evaluation(record: dict[str, Any], key: str = "") -> dict[str, Any] | None:
    """A record's evaluation: the one made as the run was trained (``key`` ""), or the one
    under other fields named ``key`` (None if the record has none)."""
    if not key:
        found: dict[str, Any] = record["eval"]
        return found
    other: dict[str, Any] | None = record.get("evals", {}).get(key)
    return other


def machine() -> str:
    """The CPU a record's timings were measured on: its model name, core count and widest
    vector units (a virtual machine's model name can be as bare as "AMD EPYC")."""
    name, flags = platform.processor() or platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                name = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
            if name and flags:
                break
    except OSError:  # not Linux
        pass
    units = [label for flag, label in VECTOR_UNITS if flag in flags][:2]
    return ", ".join([name, f"{os.cpu_count()} cores", *units])


#: /proc/cpuinfo flags that set matrix-product speed apart, widest first (machine()).
VECTOR_UNITS = (("amx_tile", "AMX"), ("avx512f", "AVX-512"), ("avx2", "AVX2"))


def grid(
    scenarios: list[str],
    seeds: list[int],
    methods: list[str],
    episodes: int,
    eval_episodes: int,
    overrides: dict[str, Any],
) -> list[Unit]:
    """The runs to train, in the order they are trained: seed-major, so that every scenario's
    first seed comes before any scenario's second, and a grid cut short (a session that ends,
    a machine given back) still covers every scenario."""
    return [
        Unit(scenario, method, seed, episodes, eval_episodes, overrides)
        for seed in seeds
        for scenario in scenarios
        for method in methods
    ]


def load_record(path: Path, unit: "Unit | PlannerUnit") -> dict[str, Any] | None:
    """The run's record if there is one that stands for it, else None."""
    if not path.exists():
        return None
    record: dict[str, Any] = json.loads(path.read_text())
    return record if stands_for(record.get("spec", {}), unit) else None


def block_means(values: list[float], block: int = CURVE_BLOCK) -> list[float]:
    """The means of consecutive blocks of ``block`` values (the last one may be shorter)."""
    return [
        sum(values[i : i + block]) / len(values[i : i + block])
        for i in range(0, len(values), block)
    ]


def rounded(value: Any, digits: int = 4) -> Any:
    """Floats rounded inside nested lists and dicts (records stay small enough to commit)."""
    if isinstance(value, float):
        return round(value, digits)
    if isinstance(value, list):
        return [rounded(v, digits) for v in value]
    if isinstance(value, dict):
        return {k: rounded(v, digits) for k, v in value.items()}
    return value


def write_record(unit: "Unit | PlannerUnit", record: dict[str, Any], records: Path) -> Path:
    """Write a finished unit's record (atomically: a reader never sees half of one); the
    spec stays exact (a rounded override would never match again), the rest is rounded."""
    path = unit.record_path(records)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({**rounded(record), "spec": record["spec"]}, separators=(",", ":")))
    tmp.replace(path)
    return path


def records_in(records: Path, planners: bool = False) -> Iterator[tuple[Path, dict[str, Any]]]:
    """Every record of a learned method in one report's folder
    (``<records>/<scenario>/<method>/seed<k>.json``), with its path; with ``planners``, the
    classical planner's records too."""
    for path in sorted(records.glob("*/*/seed*.json")):
        record: dict[str, Any] = json.loads(path.read_text())
        spec = record.get("spec", {})
        if spec.get("method") in METHODS or (planners and spec.get("name") in PLANNERS):
            yield path, record


def scenario_rank(name: str) -> int:
    """Where a scenario comes in tables: the registry's order, unknown names last."""
    return list(SCENARIOS).index(name) if name in SCENARIOS else len(SCENARIOS)


def collect(
    records: Path, episodes: int, eval_episodes: int, overrides: dict[str, Any]
) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """Every record of this budget: {scenario: {method: [record, ...] by seed}}."""
    found: dict[str, dict[str, list[dict[str, Any]]]] = {}
    stale: list[Path] = []
    for path, record in records_in(records):
        spec = record["spec"]
        if (spec.get("episodes"), spec.get("eval_episodes"), spec.get("overrides")) != (
            episodes,
            eval_episodes,
            overrides,
        ):
            continue
        if not is_current(spec):
            stale.append(path)
            continue
        found.setdefault(spec["scenario"], {}).setdefault(spec["method"], []).append(record)
    if stale:
        print(
            f"reproduce: {len(stale)} record(s) of this budget were made under other defaults "
            f"or an older record format, left out of the report (train them again with the "
            f"same arguments): {', '.join(str(p) for p in stale)}",
            file=sys.stderr,
        )
    return {
        scenario: {
            m: sorted(found[scenario][m], key=lambda r: r["spec"]["seed"])
            for m in METHODS
            if m in found[scenario]
        }
        for scenario in sorted(found, key=scenario_rank)
    }

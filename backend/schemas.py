"""Request and response bodies of the API (pydantic), with the examples the OpenAPI shows."""

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from db.models import Experiment, Run, RunStatus

#: The largest id, step or episode the API takes: JavaScript's largest exact integer, so the
#: dashboard never rounds one.
MAX_INT = 2**53 - 1
#: The named scenarios of swarmdeck.env.config.SCENARIOS (a test keeps the two equal).
Scenario = Literal["3a2o", "5a5o", "7a5o", "10a5o"]

# Names people type: letters, digits, space and a few separators; no slashes, dots-only
# names, control characters or path tricks.
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9 _:+()\-]{0,199}$"
ID = Annotated[int, Field(ge=1, le=MAX_INT)]
Seed = Annotated[int, Field(ge=0, le=2**31 - 1)]
Config = Annotated[
    dict[str, Any],
    Field(
        max_length=200,
        description="Overrides of any environment or algorithm field (docs/config.md).",
        examples=[{"episodes": 200, "n_envs": 64}],
    ),
]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class RunCreate(Strict):
    algo: Literal["maddpg", "cmd-maddpg"] = Field(examples=["cmd-maddpg"])
    scenario: Scenario = Field("3a2o", examples=["3a2o"])
    seed: Seed = 0
    config: Config = Field(default_factory=dict)
    experiment_id: ID | None = None

    model_config = ConfigDict(
        extra="forbid",
        strict=True,
        json_schema_extra={
            "examples": [
                {"algo": "cmd-maddpg", "scenario": "3a2o", "seed": 0, "config": {"episodes": 200}}
            ]
        },
    )


class ExperimentCreate(Strict):
    name: str = Field(pattern=NAME_PATTERN, examples=["MADDPG vs CMD-MADDPG on 3a2o"])
    scenario: Scenario = "3a2o"
    algos: list[Literal["maddpg", "cmd-maddpg"]] = Field(
        min_length=1, max_length=8, examples=[["maddpg", "cmd-maddpg"]]
    )
    seeds: list[Seed] = Field(min_length=1, max_length=100, examples=[[0, 1, 2, 3, 4]])
    config: Config = Field(default_factory=dict)


class RunOut(BaseModel):
    id: int
    experiment_id: int | None
    algo: str
    scenario: str
    seed: int
    status: RunStatus
    attempt: int
    attempt_limit: int
    worker_id: str | None
    episodes_done: int
    total_episodes: int
    progress: float = Field(description="episodes_done / total_episodes, in [0, 1]")
    checkpoint_episode: int | None
    reason: str
    config: dict[str, Any]
    latest: dict[str, Any] = Field(description="The last reported point's values.")
    summary: dict[str, Any]
    created_at: float = Field(description="UNIX seconds")
    started_at: float | None
    finished_at: float | None
    updated_at: float

    @classmethod
    def of(cls, run: Run) -> "RunOut":
        total = max(run.total_episodes, 1)
        return cls(
            id=run.id,
            experiment_id=run.experiment_id,
            algo=run.algo,
            scenario=run.scenario,
            seed=run.seed,
            status=run.status,
            attempt=run.attempt,
            attempt_limit=run.attempt_limit,
            worker_id=run.worker_id,
            episodes_done=run.episodes_done,
            total_episodes=run.total_episodes,
            progress=min(run.episodes_done / total, 1.0),
            checkpoint_episode=run.checkpoint_episode,
            reason=run.reason,
            config=run.config,
            latest=run.latest,
            summary=run.summary,
            created_at=run.created_at,
            started_at=run.started_at,
            finished_at=run.finished_at,
            updated_at=run.updated_at,
        )


class EventOut(BaseModel):
    at: float
    from_status: str | None
    to_status: str
    attempt: int
    reason: str


class RunDetail(RunOut):
    resolved_config: dict[str, Any]
    events: list[EventOut]
    viewer_url: str | None = Field(
        None, description="A running `swarmdeck view` of this run, if one has registered"
    )


class ViewerIn(Strict):
    url: str = Field(
        pattern=r"^https?://[A-Za-z0-9.\-]+(:[0-9]{1,5})?/?$",
        max_length=200,
        examples=["http://127.0.0.1:8080"],
    )


class RunPage(BaseModel):
    items: list[RunOut]
    total: int
    limit: int
    offset: int


class ExperimentOut(BaseModel):
    id: int
    name: str
    scenario: str
    config: dict[str, Any]
    created_at: float
    runs: list[RunOut]

    @classmethod
    def of(cls, experiment: Experiment, runs: list[Run]) -> "ExperimentOut":
        return cls(
            id=experiment.id,
            name=experiment.name,
            scenario=experiment.scenario,
            config=experiment.config,
            created_at=experiment.created_at,
            runs=[RunOut.of(r) for r in runs],
        )


class ExperimentPage(BaseModel):
    items: list[ExperimentOut]
    total: int
    limit: int
    offset: int


class ShareCreate(Strict):
    expires_in_s: Annotated[int, Field(ge=60, le=366 * 86_400)] | None = Field(
        None, description="Seconds until the link stops working; null: until revoked."
    )


class ShareOut(BaseModel):
    id: int = Field(description="The link's id, for listing and revoking it.")
    token: str = Field(description="Read-only bearer token for this experiment.")
    url: str = Field(examples=["http://127.0.0.1:8000/s/3q2Y..."])
    expires_at: float | None = Field(None, description="UNIX seconds; null: until revoked")


class ShareLinkOut(BaseModel):
    """A share link as listed: the server keeps only its token's hash, so the URL is shown
    only once, when the link is made."""

    id: int
    created_at: float = Field(description="UNIX seconds")
    expires_at: float | None = Field(None, description="UNIX seconds; null: until revoked")
    revoked: bool
    active: bool = Field(description="Neither revoked nor expired: the link opens the experiment.")


class ShareList(BaseModel):
    items: list[ShareLinkOut] = Field(description="Newest first.")


class Series(BaseModel):
    step: list[int]
    value: list[float | None]
    points: int = Field(description="Points stored for this series, before downsampling.")


class MetricsOut(BaseModel):
    run_id: int
    series: dict[str, Series]


class TrajectoryOut(BaseModel):
    episode: int
    attempt: int
    frames: list[dict[str, Any]]


class TrajectoriesOut(BaseModel):
    run_id: int
    episodes: list[int] = Field(description="Every stored episode, oldest first.")
    trajectories: list[TrajectoryOut]


class WhoAmI(BaseModel):
    kind: Literal["user", "worker", "share"] = Field(
        description="user: the admin token; worker: a worker token; share: a share link"
    )
    experiment_id: int | None = Field(description="The one experiment a share token reads")
    can_write: bool


class ConfigSchemas(BaseModel):
    algos: dict[str, dict[str, Any]] = Field(description="JSON schema of each algorithm's config")
    env: dict[str, Any] = Field(description="JSON schema of the environment's config")
    scenarios: dict[str, dict[str, int]] = Field(
        description="Named scenarios: their n_uavs, n_targets, n_threats"
    )


class Health(BaseModel):
    status: Literal["ok"]
    database: str
    version: str


# ---------------------------------------------------------------------------- worker side


class ClaimIn(Strict):
    worker_id: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.:\-]{0,127}$", examples=["host-1:0"])


class ClaimedRun(BaseModel):
    id: int
    attempt: int
    algo: str
    scenario: str
    seed: int
    config: dict[str, Any]
    lease_s: float
    checkpoint_episode: int | None


class ClaimOut(BaseModel):
    run: ClaimedRun | None


class HeartbeatIn(Strict):
    attempt: Annotated[int, Field(ge=1)]
    worker_id: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.:\-]{0,127}$")


class HeartbeatOut(BaseModel):
    lease_expires_at: float
    cancel: bool = False


class PointIn(Strict):
    step: Annotated[int, Field(ge=0, le=MAX_INT)]
    values: dict[Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]{0,63}$")], float | None] = Field(
        max_length=64
    )


class FramesIn(Strict):
    episode: Annotated[int, Field(ge=0, le=MAX_INT)]
    frames: list[dict[str, Any]] = Field(max_length=100_000)


class ReportIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    attempt: Annotated[int, Field(ge=1)]
    points: list[PointIn] = Field(default_factory=list, max_length=100_000)
    frames: list[FramesIn] = Field(default_factory=list, max_length=100)


class ReportOut(BaseModel):
    stored: int
    cancel: bool = False


class FinishIn(Strict):
    attempt: Annotated[int, Field(ge=1)]
    status: Literal["succeeded", "failed"]
    reason: str = Field("", max_length=10_000)
    retryable: bool = True
    summary: dict[str, Any] = Field(default_factory=dict)

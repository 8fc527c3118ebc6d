"""The server's settings, from the environment (``SWARMDECK_*``, ``DATABASE_URL``).

Every one has a safe default for one machine: loopback only, SQLite under ``./data``.
"""

import os
from dataclasses import dataclass, field
from pathlib import Path


def _float(name: str, default: float) -> float:
    raw = os.environ.get(name)
    try:
        return float(raw) if raw is not None else default
    except ValueError:
        raise ValueError(f"{name}: expected a number, got {raw!r}") from None


def _int(name: str, default: int) -> int:
    raw = os.environ.get(name)
    try:
        return int(raw) if raw is not None else default
    except ValueError:
        raise ValueError(f"{name}: expected an integer, got {raw!r}") from None


PLACEHOLDER_WORDS = ("replace", "change", "placeholder", "example", "secret")
MIN_TOKEN_LENGTH = 32


def check_secret(name: str, value: str | None) -> None:
    """Refuse a token that is short or still the placeholder of .env.example."""
    if value is None:
        return
    lowered = value.lower()
    if len(value) < MIN_TOKEN_LENGTH or any(word in lowered for word in PLACEHOLDER_WORDS):
        raise ValueError(
            f"{name}: refusing a placeholder or short token (need {MIN_TOKEN_LENGTH}+ random "
            "characters, e.g. python3 -c 'import secrets; print(secrets.token_urlsafe(32))')"
        )


@dataclass
class Settings:
    data_dir: Path = Path("data")
    database_url: str | None = None  # None: SQLite at data_dir/swarmdeck.db
    host: str = "127.0.0.1"
    port: int = 8000
    public_url: str | None = None  # how share links are written; default http://host:port
    user_token: str | None = None  # None: generated once and kept in data_dir/tokens.json
    worker_token: str | None = None
    lease_s: float = 30.0  # a worker that misses heartbeats this long loses its run
    sweep_interval_s: float = 2.0
    max_attempts: int = 3
    max_body_bytes: int = 1_000_000  # JSON bodies
    max_checkpoint_bytes: int = 512_000_000
    # Cost admission: episodes x max_steps x n_uavs (agent-steps) a run may ask for. The
    # paper's Table 1 budget on 10a5o is 20,000 x 100 x 10 = 2e7.
    max_run_cost: float = 2e9
    cors_origins: list[str] = field(default_factory=list)
    max_token_failures: int = 30  # unknown tokens per client address per minute, then 429
    max_sockets_per_token: int = 16  # live WebSockets open at once per token
    ws_send_timeout_s: float = 10.0  # a live client that reads nothing this long is dropped
    frontend_dir: Path = Path(__file__).resolve().parents[1] / "frontend" / "dist"

    @classmethod
    def from_env(cls) -> "Settings":
        env = os.environ
        origins = [o.strip() for o in env.get("SWARMDECK_CORS_ORIGINS", "").split(",") if o.strip()]
        return cls(
            data_dir=Path(env.get("SWARMDECK_DATA", "data")),
            database_url=env.get("DATABASE_URL") or None,
            host=env.get("SWARMDECK_HOST", "127.0.0.1"),
            port=_int("SWARMDECK_PORT", 8000),
            public_url=env.get("SWARMDECK_PUBLIC_URL") or None,
            user_token=env.get("SWARMDECK_ADMIN_TOKEN") or None,
            worker_token=env.get("SWARMDECK_WORKER_TOKEN") or None,
            lease_s=_float("SWARMDECK_LEASE_S", 30.0),
            sweep_interval_s=_float("SWARMDECK_SWEEP_INTERVAL_S", 2.0),
            max_attempts=_int("SWARMDECK_MAX_ATTEMPTS", 3),
            max_body_bytes=_int("SWARMDECK_MAX_BODY_BYTES", 1_000_000),
            max_run_cost=_float("SWARMDECK_MAX_RUN_COST", 2e9),
            cors_origins=origins,
        )

    def __post_init__(self) -> None:
        check_secret("SWARMDECK_ADMIN_TOKEN", self.user_token)
        check_secret("SWARMDECK_WORKER_TOKEN", self.worker_token)
        for name, value, low in (
            ("SWARMDECK_LEASE_S", self.lease_s, 1.0),
            ("SWARMDECK_SWEEP_INTERVAL_S", self.sweep_interval_s, 0.05),
            ("SWARMDECK_MAX_ATTEMPTS", self.max_attempts, 1),
            ("SWARMDECK_MAX_BODY_BYTES", self.max_body_bytes, 1_000),
            ("SWARMDECK_PORT", self.port, 0),
        ):
            if not value >= low:
                raise ValueError(f"{name}: expected at least {low}, got {value}")

    @property
    def base_url(self) -> str:
        return self.public_url or f"http://{self.host}:{self.port}"

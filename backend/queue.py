"""The run queue's state machine, on the database.

    queued --claim--> running --finish--> succeeded | failed
       |                 |  \\--lease expired / retryable failure, attempts left--> queued
       |                 \\--cancel--> cancelled
       \\--cancel--> cancelled          failed | cancelled --retry--> queued

A worker claims atomically (``FOR UPDATE SKIP LOCKED`` on PostgreSQL; SQLite's single
``BEGIN IMMEDIATE`` writer on SQLite) and holds a lease it renews with heartbeats and
reports. Every write of a worker carries its attempt number; once the run has moved on (a
sweeper re-queued it, the user cancelled it), that attempt is stale and its writes are
refused with :class:`StaleAttemptError`. Every transition is recorded as a :class:`RunEvent`.
"""

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import delete, select
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.orm import Session

from db.engine import Database
from db.models import (
    FINAL,
    Checkpoint,
    MetricPoint,
    Run,
    RunEvent,
    RunStatus,
    TrajectoryFrame,
)

S = RunStatus
ALLOWED: dict[RunStatus, frozenset[RunStatus]] = {
    S.queued: frozenset({S.running, S.cancelled}),
    S.running: frozenset({S.succeeded, S.failed, S.cancelled, S.queued}),
    S.succeeded: frozenset(),
    S.failed: frozenset({S.queued}),
    S.cancelled: frozenset({S.queued}),
}
KEEP_CHECKPOINTS = 2  # files per run; older ones are deleted as new ones arrive


class ConflictError(Exception):
    """The request is valid but the run's state does not allow it (HTTP 409)."""


class StaleAttemptError(ConflictError):
    """A worker's attempt that is no longer the run's current, running attempt."""


class NotFoundError(Exception):
    """No such run (HTTP 404)."""


def transition(session: Session, run: Run, to: RunStatus, reason: str, now: float) -> None:
    """Move a run to ``to`` (checked against ALLOWED) and record the event."""
    if to not in ALLOWED[run.status]:
        raise ConflictError(f"run {run.id} is {run.status.value}; it cannot become {to.value}")
    session.add(
        RunEvent(
            run_id=run.id,
            at=now,
            from_status=run.status.value,
            to_status=to.value,
            attempt=run.attempt,
            reason=reason,
        )
    )
    run.status = to
    run.reason = reason
    run.updated_at = now
    if to in FINAL:
        run.finished_at = now
    if to is not S.running:
        run.worker_id = None
        run.lease_expires_at = None


def get_run(session: Session, run_id: int, lock: bool = False) -> Run:
    query = select(Run).where(Run.id == run_id)
    if lock:
        query = query.with_for_update()
    run = session.scalars(query).first()
    if run is None:
        raise NotFoundError(f"run {run_id} not found")
    return run


def create_run(
    session: Session,
    *,
    algo: str,
    scenario: str,
    seed: int,
    config: dict[str, Any],
    resolved: dict[str, Any],
    total_episodes: int,
    max_attempts: int,
    experiment_id: int | None = None,
    now: float | None = None,
) -> Run:
    now = time.time() if now is None else now
    run = Run(
        experiment_id=experiment_id,
        algo=algo,
        scenario=scenario,
        seed=seed,
        config=config,
        resolved_config=resolved,
        status=S.queued,
        attempt=0,
        attempt_limit=max_attempts,
        total_episodes=total_episodes,
        episodes_done=0,
        reason="created",
        summary={},
        latest={},
        created_at=now,
        updated_at=now,
    )
    session.add(run)
    session.flush()
    session.add(
        RunEvent(
            run_id=run.id, at=now, from_status=None, to_status="queued", attempt=0, reason="created"
        )
    )
    return run


def _discard_beyond_checkpoint(session: Session, run: Run) -> None:
    """Drop what a dead attempt stored past the checkpoint the next attempt resumes from."""
    start = run.checkpoint_episode or 0
    session.execute(
        delete(MetricPoint).where(MetricPoint.run_id == run.id, MetricPoint.step >= start)
    )
    session.execute(
        delete(TrajectoryFrame).where(
            TrajectoryFrame.run_id == run.id, TrajectoryFrame.episode >= start
        )
    )
    run.episodes_done = start


def claim(db: Database, worker_id: str, lease_s: float, now: float | None = None) -> Run | None:
    """Atomically take the oldest queued run for ``worker_id``, or None."""
    now = time.time() if now is None else now
    with db.write() as session:
        query = select(Run).where(Run.status == S.queued).order_by(Run.created_at, Run.id).limit(1)
        if not db.is_sqlite:
            query = query.with_for_update(skip_locked=True)
        run = session.scalars(query).first()
        if run is None:
            return None
        run.attempt += 1
        transition(session, run, S.running, f"claimed by worker {worker_id}", now)
        run.worker_id = worker_id
        run.lease_expires_at = now + lease_s
        run.started_at = run.started_at or now
        _discard_beyond_checkpoint(session, run)
        return run


def _current(session: Session, run_id: int, attempt: int) -> Run:
    """The run, if ``attempt`` is its current running attempt; else :class:`StaleAttemptError`."""
    run = get_run(session, run_id, lock=True)
    if run.status is not S.running or run.attempt != attempt:
        raise StaleAttemptError(
            f"run {run_id} attempt {attempt} is stale: the run is {run.status.value} "
            f"at attempt {run.attempt}"
        )
    return run


def heartbeat(db: Database, run_id: int, attempt: int, lease_s: float) -> float:
    """Renew the lease; returns its new expiry."""
    now = time.time()
    with db.write() as session:
        run = _current(session, run_id, attempt)
        run.lease_expires_at = now + lease_s
        run.updated_at = now
        return run.lease_expires_at


def _finite_or_none(value: Any) -> float | None:
    if value is None or isinstance(value, bool):
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def _insert_points(session: Session, sqlite: bool, rows: list[dict[str, Any]]) -> int:
    """Insert points, skipping keys already stored; returns how many were new.

    SQLite: one ``INSERT OR IGNORE`` executemany on the driver (its rowcount is the rows
    inserted), several times faster than compiling the ORM insert. PostgreSQL: an
    executemany that SQLAlchemy batches into multi-row INSERTs, with RETURNING to count.
    """
    if sqlite:
        result = session.connection().exec_driver_sql(
            "INSERT OR IGNORE INTO metric_points (run_id, series, step, value) VALUES (?, ?, ?, ?)",
            [(r["run_id"], r["series"], r["step"], r["value"]) for r in rows],
        )
        return int(result.rowcount)
    statement = pg_insert(MetricPoint).on_conflict_do_nothing().returning(MetricPoint.step)
    return len(session.execute(statement, rows).all())


@dataclass
class Stored:
    """What a report added: the count of new points, and the new points and frames to push
    to live viewers (a re-sent batch adds, and pushes, nothing)."""

    count: int
    points: list[dict[str, Any]]
    frames: list[tuple[int, list[Any]]]


def report(
    db: Database,
    run_id: int,
    attempt: int,
    points: list[tuple[int, dict[str, float | None]]],
    frames: list[tuple[int, list[Any]]],
    lease_s: float,
) -> Stored:
    """Store a batch of points and frames, skipping what is already stored.

    A point already stored (same run, series, step) is left as it is, so a batch re-sent
    after a lost acknowledgement stores nothing twice, and nothing is pushed live twice.
    """
    now = time.time()
    with db.write() as session:
        run = _current(session, run_id, attempt)
        seen: set[tuple[str, int]] = set()
        if points:
            steps = [step for step, _ in points]
            seen = set(
                session.execute(
                    select(MetricPoint.series, MetricPoint.step).where(
                        MetricPoint.run_id == run_id,
                        MetricPoint.step >= min(steps),
                        MetricPoint.step <= max(steps),
                    )
                )
            )
        fresh: dict[int, dict[str, float | None]] = {}
        for step, values in points:
            for series, value in values.items():
                if (series, step) not in seen:
                    fresh.setdefault(step, {})[series] = _finite_or_none(value)
        rows = [
            {"run_id": run_id, "series": series, "step": step, "value": value}
            for step, values in fresh.items()
            for series, value in values.items()
        ]
        count = _insert_points(session, db.is_sqlite, rows) if rows else 0
        episodes = [episode for episode, _ in frames]
        stored_episodes = set(
            session.scalars(
                select(TrajectoryFrame.episode).where(
                    TrajectoryFrame.run_id == run_id, TrajectoryFrame.episode.in_(episodes)
                )
            )
        )
        new_frames = [(e, f) for e, f in frames if e not in stored_episodes]
        for episode, episode_frames in new_frames:
            session.add(
                TrajectoryFrame(
                    run_id=run_id,
                    episode=episode,
                    attempt=attempt,
                    frames=episode_frames,
                    created_at=now,
                )
            )
        if points:
            last_step, last_values = max(points, key=lambda p: p[0])
            if last_step + 1 >= run.episodes_done:
                run.episodes_done = last_step + 1
                run.latest = {k: _finite_or_none(v) for k, v in last_values.items()}
        run.lease_expires_at = now + lease_s
        run.updated_at = now
    new_points = [{"step": step, "values": values} for step, values in sorted(fresh.items())]
    return Stored(count, new_points, new_frames)


def extend_leases(db: Database, lease_s: float) -> int:
    """At start-up: give every running run a fresh lease, so that an outage of the backend
    longer than the lease does not re-queue runs whose workers are alive and retrying."""
    now = time.time()
    with db.write() as session:
        runs = session.scalars(select(Run).where(Run.status == S.running)).all()
        for run in runs:
            run.lease_expires_at = now + lease_s
        return len(runs)


def add_checkpoint(
    db: Database,
    data_dir: Path,
    run_id: int,
    attempt: int,
    episode: int,
    upload: Path,
    sha256: str,
    size: int,
) -> Checkpoint:
    """Keep an uploaded checkpoint file (already streamed to ``upload``; never unpickled).

    The same (attempt, episode) uploaded twice keeps the newest bytes under one record.
    """
    now = time.time()
    folder = data_dir / "checkpoints" / f"run-{run_id}"
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f"episode-{episode}-attempt-{attempt}.pt"
    with db.write() as session:
        try:
            run = _current(session, run_id, attempt)
        except StaleAttemptError:
            upload.unlink(missing_ok=True)
            raise
        if episode > run.episodes_done:
            upload.unlink(missing_ok=True)
            raise ConflictError(
                f"episode: checkpoint at episode {episode} is ahead of the "
                f"{run.episodes_done} episodes whose points have arrived"
            )
        upload.replace(target)
        relative = str(target.relative_to(data_dir))
        record = session.scalars(
            select(Checkpoint).where(Checkpoint.run_id == run_id, Checkpoint.path == relative)
        ).first()
        if record is None:
            record = Checkpoint(run_id=run_id, attempt=attempt, episode=episode, path=relative)
            session.add(record)
        record.size, record.sha256, record.created_at = size, sha256, now
        run.checkpoint_episode = max(run.checkpoint_episode or 0, episode)
        run.updated_at = now
        session.flush()
        old = session.scalars(
            select(Checkpoint)
            .where(Checkpoint.run_id == run_id)
            .order_by(Checkpoint.episode.desc(), Checkpoint.id.desc())
            .offset(KEEP_CHECKPOINTS)
        ).all()
        for stale in old:
            (data_dir / stale.path).unlink(missing_ok=True)
            session.delete(stale)
        return record


def latest_checkpoint(db: Database, run_id: int) -> Checkpoint | None:
    with db.read() as session:
        get_run(session, run_id)
        return session.scalars(
            select(Checkpoint)
            .where(Checkpoint.run_id == run_id)
            .order_by(Checkpoint.episode.desc(), Checkpoint.id.desc())
            .limit(1)
        ).first()


def finish(
    db: Database,
    run_id: int,
    attempt: int,
    status: RunStatus,
    reason: str,
    retryable: bool,
    summary: dict[str, Any],
) -> Run:
    """The worker's last word on an attempt: succeeded, or failed (re-queued if it may)."""
    now = time.time()
    with db.write() as session:
        run = _current(session, run_id, attempt)
        if status is S.succeeded:
            run.summary = summary
            transition(session, run, S.succeeded, reason or "finished", now)
        elif retryable and run.attempt < run.attempt_limit:
            transition(
                session,
                run,
                S.queued,
                f"attempt {attempt} failed ({reason}); re-queued",
                now,
            )
        else:
            tail = "" if not retryable else f" after {run.attempt} attempts"
            transition(session, run, S.failed, f"{reason}{tail}", now)
        return run


def sweep(db: Database, now: float | None = None) -> list[Run]:
    """Re-queue (or fail, when out of attempts) every running run whose lease expired."""
    now = time.time() if now is None else now
    changed = []
    with db.write() as session:
        query = select(Run).where(Run.status == S.running, Run.lease_expires_at < now)
        if not db.is_sqlite:
            query = query.with_for_update(skip_locked=True)
        for run in session.scalars(query).all():
            worker = run.worker_id
            if run.attempt < run.attempt_limit:
                transition(
                    session,
                    run,
                    S.queued,
                    f"lease of worker {worker} expired at attempt {run.attempt}; re-queued",
                    now,
                )
            else:
                transition(
                    session,
                    run,
                    S.failed,
                    f"lease of worker {worker} expired at attempt {run.attempt}, the last "
                    f"of {run.attempt_limit}",
                    now,
                )
            changed.append(run)
    return changed


def cancel(db: Database, run_id: int, reason: str = "cancelled by user") -> Run:
    now = time.time()
    with db.write() as session:
        run = get_run(session, run_id, lock=True)
        if run.status in FINAL:
            raise ConflictError(f"run {run_id} is already {run.status.value}")
        transition(session, run, S.cancelled, reason, now)
        return run


def retry(db: Database, run_id: int, max_attempts: int) -> Run:
    now = time.time()
    with db.write() as session:
        run = get_run(session, run_id, lock=True)
        if run.status not in (S.failed, S.cancelled):
            raise ConflictError(
                f"run {run_id} is {run.status.value}; only failed or cancelled runs retry"
            )
        run.attempt_limit = run.attempt + max_attempts
        run.finished_at = None
        transition(session, run, S.queued, "retried by user", now)
        return run


def delete_run(db: Database, data_dir: Path, run_id: int) -> None:
    with db.write() as session:
        run = get_run(session, run_id, lock=True)
        if run.status is S.running:
            raise ConflictError(f"run {run_id} is running; cancel it first")
        for record in session.scalars(select(Checkpoint).where(Checkpoint.run_id == run_id)):
            (data_dir / record.path).unlink(missing_ok=True)
        session.delete(run)

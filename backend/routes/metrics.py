"""A run's stored series (downsampled, or whole as JSON and CSV) and its recorded episodes."""

import csv
import io
from typing import Annotated

import numpy as np
from fastapi import APIRouter, Query, Response
from fastapi.responses import JSONResponse, PlainTextResponse
from sqlalchemy import select

from backend.context import ERRORS, AppContext, Ctx, Reader, RunId, not_found
from backend.schemas import MAX_INT, MetricsOut, Series, TrajectoriesOut, TrajectoryOut
from db.models import MetricPoint, TrajectoryFrame

router = APIRouter(tags=["metrics"])


class CSVResponse(PlainTextResponse):
    """A CSV body, documented as ``text/csv`` in the OpenAPI schema."""

    media_type = "text/csv"


def stored_series(
    ctx: AppContext, run_id: int, names: list[str] | None
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every stored point of a run's series (or of ``names``): steps and values, NaN for
    a missing value."""
    query = select(MetricPoint.series, MetricPoint.step, MetricPoint.value).where(
        MetricPoint.run_id == run_id
    )
    if names:
        query = query.where(MetricPoint.series.in_(names))
    out: dict[str, tuple[list[int], list[float]]] = {}
    with ctx.db.read() as session:
        for series, step, value in session.execute(
            query.order_by(MetricPoint.series, MetricPoint.step)
        ):
            steps, values = out.setdefault(series, ([], []))
            steps.append(step)
            values.append(np.nan if value is None else value)
    return {
        k: (np.asarray(s, dtype=np.int64), np.asarray(v, dtype=np.float64))
        for k, (s, v) in out.items()
    }


@router.get("/api/runs/{run_id}/metrics", response_model=MetricsOut, responses=ERRORS)
def metrics(
    run_id: RunId,
    who: Reader,
    ctx: Ctx,
    series: Annotated[
        str | None,
        Query(
            max_length=2000,
            pattern=r"^[a-z0-9_,]*$",
            description="Comma-separated series names",
        ),
    ] = None,
    max_points: Annotated[int, Query(ge=10, le=100_000)] = 2000,
) -> MetricsOut:
    """Series of a run, each downsampled on the server to at most ``max_points`` with
    MinMax-LTTB (the extremes are kept)."""
    from backend.downsample import downsample

    ctx.load_run(who, run_id)
    names = [s for s in series.split(",") if s] if series else None
    out = {}
    for name, (steps, values) in stored_series(ctx, run_id, names).items():
        keep = downsample(steps, values, max_points)
        out[name] = Series(
            step=steps[keep].tolist(),
            value=[None if np.isnan(v) else float(v) for v in values[keep]],
            points=len(steps),
        )
    return MetricsOut(run_id=run_id, series=out)


@router.get("/api/runs/{run_id}/metrics.json", responses=ERRORS)
def metrics_json(run_id: RunId, who: Reader, ctx: Ctx) -> Response:
    """Every stored point of every series, in full."""
    ctx.load_run(who, run_id)
    data = {
        name: {
            "step": steps.tolist(),
            "value": [None if np.isnan(v) else float(v) for v in values],
        }
        for name, (steps, values) in stored_series(ctx, run_id, None).items()
    }
    return JSONResponse(
        {"run_id": run_id, "series": data},
        headers={"Content-Disposition": f'attachment; filename="run-{run_id}-metrics.json"'},
    )


@router.get("/api/runs/{run_id}/metrics.csv", responses=ERRORS, response_class=CSVResponse)
def metrics_csv(run_id: RunId, who: Reader, ctx: Ctx) -> Response:
    """Every stored point, one row per step, one column per series."""
    ctx.load_run(who, run_id)
    table = stored_series(ctx, run_id, None)
    names = sorted(table)
    rows: dict[int, dict[str, float]] = {}
    for name in names:
        steps, values = table[name]
        for step, value in zip(steps.tolist(), values.tolist(), strict=True):
            rows.setdefault(step, {})[name] = value
    buffer = io.StringIO()
    out = csv.writer(buffer)
    out.writerow(["episode", *names])
    for step in sorted(rows):
        row = rows[step]
        out.writerow([step, *("" if np.isnan(row.get(n, np.nan)) else repr(row[n]) for n in names)])
    return CSVResponse(
        buffer.getvalue(),
        headers={"Content-Disposition": f'attachment; filename="run-{run_id}-metrics.csv"'},
    )


@router.get("/api/runs/{run_id}/trajectories", response_model=TrajectoriesOut, responses=ERRORS)
def trajectories(
    run_id: RunId,
    who: Reader,
    ctx: Ctx,
    episode: Annotated[int | None, Query(ge=0, le=MAX_INT)] = None,
    last: Annotated[int, Query(ge=0, le=50)] = 1,
) -> TrajectoriesOut:
    """Stored episodes of environment 0 for playback: one ``episode``, or the ``last`` N."""
    ctx.load_run(who, run_id)
    with ctx.db.read() as session:
        episodes = list(
            session.scalars(
                select(TrajectoryFrame.episode)
                .where(TrajectoryFrame.run_id == run_id)
                .order_by(TrajectoryFrame.episode)
            )
        )
        query = select(TrajectoryFrame).where(TrajectoryFrame.run_id == run_id)
        if episode is not None:
            query = query.where(TrajectoryFrame.episode == episode)
        else:
            query = query.order_by(TrajectoryFrame.episode.desc()).limit(last)
        rows = session.scalars(query).all()
        items = sorted(
            (TrajectoryOut(episode=r.episode, attempt=r.attempt, frames=r.frames) for r in rows),
            key=lambda t: t.episode,
        )
    if episode is not None and not items:
        raise not_found(f"episode {episode} of run {run_id}")
    return TrajectoriesOut(run_id=run_id, episodes=episodes, trajectories=items)

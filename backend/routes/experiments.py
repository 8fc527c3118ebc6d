"""Experiments (a grid of runs: algorithms x seeds) and their read-only share links."""

import time
from typing import Annotated

from fastapi import APIRouter, Query, Response
from fastapi import Path as PathParam
from sqlalchemy import func, select

from backend import auth
from backend.auth import Principal
from backend.context import (
    CONFIG_ERRORS,
    ERRORS,
    AppContext,
    Ctx,
    ExperimentId,
    Reader,
    Writer,
    not_found,
)
from backend.routes.runs import new_run
from backend.runconfig import ConfigError, resolve
from backend.schemas import (
    MAX_INT,
    ExperimentCreate,
    ExperimentOut,
    ExperimentPage,
    RunCreate,
    ShareCreate,
    ShareLinkOut,
    ShareList,
    ShareOut,
)
from db.models import Experiment, Run, ShareLink

router = APIRouter(tags=["experiments"])


@router.post(
    "/api/experiments",
    status_code=201,
    response_model=ExperimentOut,
    responses=CONFIG_ERRORS,
)
def create_experiment(body: ExperimentCreate, _: Writer, ctx: Ctx) -> ExperimentOut:
    """A grid of runs: every algorithm x every seed, on one scenario and config."""
    for algo in body.algos:  # validate everything before writing anything
        resolve(algo, body.scenario, body.config, ctx.settings.max_run_cost)
    if len(set(body.algos)) != len(body.algos) or len(set(body.seeds)) != len(body.seeds):
        raise ConfigError(("algos",), "algos and seeds must not repeat")
    now = time.time()
    with ctx.db.write() as session:
        experiment = Experiment(
            name=body.name, scenario=body.scenario, config=body.config, created_at=now
        )
        session.add(experiment)
        session.flush()
        runs = [
            new_run(
                ctx,
                session,
                RunCreate(algo=algo, scenario=body.scenario, seed=seed, config=body.config),
                experiment.id,
            )
            for algo in body.algos
            for seed in body.seeds
        ]
        return ExperimentOut.of(experiment, runs)


@router.get("/api/experiments", response_model=ExperimentPage, responses=ERRORS)
def list_experiments(
    who: Reader,
    ctx: Ctx,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
) -> ExperimentPage:
    """Experiments, newest first, each with its runs."""
    query = select(Experiment)
    if who.kind == "share":
        query = query.where(Experiment.id == who.experiment_id)
    with ctx.db.read() as session:
        total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
        experiments = session.scalars(
            query.order_by(Experiment.id.desc()).limit(limit).offset(offset)
        ).all()
        ids = [e.id for e in experiments]
        runs: dict[int, list[Run]] = {i: [] for i in ids}
        for run in session.scalars(select(Run).where(Run.experiment_id.in_(ids)).order_by(Run.id)):
            runs[run.experiment_id or 0].append(run)
        items = [ExperimentOut.of(e, runs[e.id]) for e in experiments]
    return ExperimentPage(items=items, total=total, limit=limit, offset=offset)


def load_experiment(ctx: AppContext, experiment_id: int, who: Principal) -> ExperimentOut:
    """One experiment with its runs, if this token may see it."""
    if who.kind == "share" and who.experiment_id != experiment_id:
        raise not_found(f"experiment {experiment_id}")
    with ctx.db.read() as session:
        experiment = session.get(Experiment, experiment_id)
        if experiment is None:
            raise not_found(f"experiment {experiment_id}")
        runs = session.scalars(
            select(Run).where(Run.experiment_id == experiment_id).order_by(Run.id)
        ).all()
        return ExperimentOut.of(experiment, list(runs))


@router.get("/api/experiments/{experiment_id}", response_model=ExperimentOut, responses=ERRORS)
def get_experiment(experiment_id: ExperimentId, who: Reader, ctx: Ctx) -> ExperimentOut:
    return load_experiment(ctx, experiment_id, who)


@router.post(
    "/api/experiments/{experiment_id}/share",
    status_code=201,
    response_model=ShareOut,
    responses=ERRORS,
)
def share(
    experiment_id: ExperimentId, _: Writer, ctx: Ctx, body: ShareCreate | None = None
) -> ShareOut:
    """A read-only link to this experiment; its token reads the experiment and its runs,
    until revoked or, with ``expires_in_s``, until it expires."""
    token = auth.new_token()
    now = time.time()
    expires = now + body.expires_in_s if body and body.expires_in_s else None
    with ctx.db.write() as session:
        if session.get(Experiment, experiment_id) is None:
            raise not_found(f"experiment {experiment_id}")
        link = ShareLink(
            experiment_id=experiment_id,
            token_hash=auth.digest(token),
            created_at=now,
            revoked=False,
            expires_at=expires,
        )
        session.add(link)
        session.flush()
        link_id = link.id
    return ShareOut(
        id=link_id, token=token, url=f"{ctx.settings.base_url}/s/{token}", expires_at=expires
    )


@router.get("/api/experiments/{experiment_id}/shares", response_model=ShareList, responses=ERRORS)
def list_shares(experiment_id: ExperimentId, _: Writer, ctx: Ctx) -> ShareList:
    """Every share link of this experiment, newest first, revoked and expired ones too: so
    that a link made in any browser can be revoked from any other."""
    now = time.time()
    with ctx.db.read() as session:
        if session.get(Experiment, experiment_id) is None:
            raise not_found(f"experiment {experiment_id}")
        links = session.scalars(
            select(ShareLink)
            .where(ShareLink.experiment_id == experiment_id)
            .order_by(ShareLink.id.desc())
        ).all()
        return ShareList(
            items=[
                ShareLinkOut(
                    id=link.id,
                    created_at=link.created_at,
                    expires_at=link.expires_at,
                    revoked=link.revoked,
                    active=not link.revoked and (link.expires_at is None or link.expires_at > now),
                )
                for link in links
            ]
        )


@router.delete(
    "/api/experiments/{experiment_id}/shares/{share_id}", status_code=204, responses=ERRORS
)
def revoke_share_by_id(
    experiment_id: ExperimentId,
    share_id: Annotated[int, PathParam(ge=1, le=MAX_INT, description="A share link's id")],
    _: Writer,
    ctx: Ctx,
) -> Response:
    """Revoke a share link by its id (as listed): its token stops working at once."""
    with ctx.db.write() as session:
        link = session.get(ShareLink, share_id)
        if link is None or link.experiment_id != experiment_id:
            raise not_found(f"share link {share_id}")
        link.revoked = True
    return Response(status_code=204)


@router.delete("/api/experiments/{experiment_id}/share/{token}", status_code=204, responses=ERRORS)
def revoke_share(
    experiment_id: ExperimentId,
    token: Annotated[str, PathParam(max_length=100)],
    _: Writer,
    ctx: Ctx,
) -> Response:
    """Revoke a share link: its token stops working at once."""
    with ctx.db.write() as session:
        link = session.scalars(
            select(ShareLink).where(
                ShareLink.token_hash == auth.digest(token),
                ShareLink.experiment_id == experiment_id,
            )
        ).first()
        if link is None:
            raise not_found("share link")
        link.revoked = True
    return Response(status_code=204)

"""The app's routes, one router per area. ``backend.app.create_app`` includes the API's
routers in this order (the order of the OpenAPI schema), then mounts the dashboard's assets
and includes ``frontend.router``, whose catch-all must come last."""

from backend.routes import experiments, live, meta, metrics, runs, worker

API_ROUTERS = (
    meta.router,
    runs.router,
    metrics.router,
    experiments.router,
    worker.router,
    live.router,
)

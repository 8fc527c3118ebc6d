"""The worker agent: claims queued runs from the backend and trains them.

    python -m workers --api http://127.0.0.1:8000 --token T [--slots N] [--data DIR]
    python -m workers --api http://HOST:8000 --token T --ray HOST:6379

- ``agent``       the claim loop and its slots (one run per slot).
- ``supervisor``  one claimed run from claim to finish: heartbeats, events, outbox, outcome.
- ``executor``    where a run's training process lives (a local subprocess).
- ``ray_executor`` with ``--ray``: each claimed run as a Ray task, watched and cancelled from
  the agent (imports Ray; nothing else here does).
- ``ray_task``    the Ray task on its node: the same supervisor, with a local executor.
- ``runner``      the training process itself (``python -m workers.runner SPEC.json``).
- ``outbox``      the ordered, batched, retried queue of what a run still has to send.
- ``api``         the backend's worker endpoints over HTTP (httpx).
- ``events``      the JSON-lines protocol between the runner and the supervisor.

The package imports ``swarmdeck`` and httpx, never ``backend`` or ``db`` (shared/design.md §1):
a worker needs only the backend's URL and a worker token. The agent process itself never imports
torch; only the runner does.

Choices the contract leaves open (the supervisor's docstring has the details):
- A run whose backend answers 409 is dropped: training killed, pending data forgotten, no finish.
- ``cancel: true`` ends training (SIGTERM, then SIGKILL after --grace) and finishes the run
  failed, reason "cancelled at the backend's request", retryable false.
- A stopping worker (SIGINT/SIGTERM) ends its runs the same way but finishes them failed,
  retryable true, so the backend can re-queue them at once; a second signal kills at once and
  leaves the runs to the backend's lease sweeper.
- Checkpoints: each is uploaded after the points before it; one still waiting when a newer one
  arrives is skipped (the backend resumes from the newest). Uploaded files are deleted; a run's
  folder keeps spec.json, config.json and stderr.log.
"""

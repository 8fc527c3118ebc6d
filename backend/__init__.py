"""The experiment server: FastAPI app, run queue, auth and share links, live streams.

``backend.app.create_app(settings)`` builds the app; ``swarmdeck serve`` (backend.cli) runs
it with a local worker. It imports ``db`` and swarmdeck's torch-free config schemas, never
the torch code, and it never trains (shared/design.md §1).
"""

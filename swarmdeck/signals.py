"""How the command line hears Ctrl-C and SIGTERM: one handler for both while inside a block."""

import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

Handler = Callable[[int, FrameType | None], None]


@contextmanager
def stop_signals_handled(handler: Handler) -> Iterator[None]:
    """While inside, SIGINT and SIGTERM call ``handler`` (whatever the process inherited,
    SIG_IGN included); on leaving, the handlers from before are back."""
    stops = (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.signal(sig, handler) for sig in stops}
    try:
        yield
    finally:
        for sig, before in previous.items():
            signal.signal(sig, before)

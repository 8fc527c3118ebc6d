"""Where a run's training process lives: the seam between a supervisor and its process.

A supervisor needs five things of a run's process: start it from a spec file, read its event
lines, poll/wait for its exit code, stop it (politely, then not), and the end of its stderr.
``LocalExecutor`` runs ``python -m workers.runner`` as a subprocess of this worker. On Ray
(workers.ray_executor) the seam sits one level up: the whole supervisor runs inside a Ray task
on its node (workers.ray_task), with a ``LocalExecutor`` there, so events never cross Ray.
"""

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Protocol

import workers

#: The directory that holds the ``workers`` package, so ``-m workers.runner`` always imports.
PACKAGE_ROOT = Path(workers.__file__).resolve().parent.parent


class RunProcess(Protocol):
    """One started training process."""

    @property
    def pid(self) -> int | None:
        """The OS process id, where there is one."""

    def events(self) -> Iterator[str]:
        """Its event lines, until it exits (one reader only)."""

    def poll(self) -> int | None:
        """The exit code (negative: killed by that signal), or None while it runs."""

    def wait(self, timeout: float | None = None) -> int | None:
        """The exit code once it has exited, or None after ``timeout`` seconds."""

    def terminate(self) -> None:
        """Asks it to stop (SIGTERM): it ends training at its next step."""

    def kill(self) -> None:
        """Stops it at once (SIGKILL)."""

    def stderr_tail(self, max_lines: int = 20) -> str:
        """The last lines it wrote to stderr."""


class Executor(Protocol):
    """Starts training processes."""

    def start(self, spec_path: Path, stderr_path: Path) -> RunProcess:
        """Starts ``workers.runner`` on ``spec_path``; its stderr goes to ``stderr_path``."""


class LocalProcess:
    """A ``workers.runner`` subprocess, in its own session (a Ctrl-C reaches only the agent)."""

    def __init__(self, spec_path: Path, stderr_path: Path) -> None:
        self.stderr_path = stderr_path
        with stderr_path.open("ab") as stderr:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "workers.runner", str(spec_path)],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=stderr,
                cwd=PACKAGE_ROOT,
                start_new_session=True,
            )
        assert self.process.stdout is not None
        self.stdout: IO[bytes] = self.process.stdout

    @property
    def pid(self) -> int | None:
        return self.process.pid

    def events(self) -> Iterator[str]:
        with self.stdout:
            for line in self.stdout:
                text = line.decode("utf-8", errors="replace").strip()
                if text:
                    yield text

    def poll(self) -> int | None:
        return self.process.poll()

    def wait(self, timeout: float | None = None) -> int | None:
        try:
            return self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def terminate(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()

    def stderr_tail(self, max_lines: int = 20) -> str:
        try:
            with self.stderr_path.open("rb") as f:
                f.seek(0, os.SEEK_END)
                f.seek(max(0, f.tell() - 16_384))
                text = f.read().decode("utf-8", errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-max_lines:])


class LocalExecutor:
    """Runs each run as a local subprocess of this worker (the default)."""

    def start(self, spec_path: Path, stderr_path: Path) -> RunProcess:
        return LocalProcess(spec_path, stderr_path)

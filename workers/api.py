"""The backend's worker endpoints (``/api/worker/...``) over HTTP, with typed failures.

Every call carries ``Authorization: Bearer <worker token>``. Failures are sorted by what the
caller should do about them:

- ``TransientError``        network error, timeout, 5xx, 408 or 429: keep the data, retry later.
- ``StaleAttemptError``     409: the attempt is stale or the run no longer running; stop, drop.
- ``TokenRefusedError``     401/403: the worker token was refused.
- ``RequestRejectedError``  any other 4xx: the request itself is wrong; retrying will not help.
"""

import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

from workers.events import dumps


class ApiError(Exception):
    """A worker call that did not succeed."""


class TransientError(ApiError):
    """The backend could not be reached or answered 5xx/408/429; the same call may succeed."""


class StaleAttemptError(ApiError):
    """409: the attempt is stale or the run is no longer running."""


class TokenRefusedError(ApiError):
    """401/403: the backend refused the worker token."""


class RequestRejectedError(ApiError):
    """Another 4xx: the backend refused this request as it is."""


@dataclass(frozen=True)
class ClaimedRun:
    """A run the backend has handed to this worker, for one attempt."""

    id: int
    attempt: int
    algo: str
    scenario: str
    seed: int
    config: dict[str, Any]
    lease_s: float
    checkpoint_episode: int | None

    @classmethod
    def from_json(cls, body: dict[str, Any]) -> "ClaimedRun":
        episode = body.get("checkpoint_episode")
        return cls(
            id=int(body["id"]),
            attempt=int(body["attempt"]),
            algo=str(body["algo"]),
            scenario=str(body["scenario"]),
            seed=int(body["seed"]),
            config=dict(body.get("config") or {}),
            lease_s=float(body["lease_s"]),
            checkpoint_episode=None if episode is None else int(episode),
        )


class Backoff:
    """Exponential delays with jitter, from ``first`` doubling up to ``cap`` seconds."""

    def __init__(self, first: float = 0.2, cap: float = 5.0) -> None:
        self.first = first
        self.cap = cap
        self.delay = first

    def next(self) -> float:
        delay = self.delay
        self.delay = min(self.cap, self.delay * 2)
        return delay * random.uniform(0.8, 1.2)

    def reset(self) -> None:
        self.delay = self.first


class WorkerApi:
    """One worker's client of the backend (thread-safe: httpx pools the connections)."""

    def __init__(
        self,
        base_url: str,
        token: str,
        worker_id: str,
        timeout_s: float = 30.0,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self.worker_id = worker_id
        self.client = httpx.Client(
            base_url=self.base_url,
            headers={"Authorization": f"Bearer {token}"},
            timeout=httpx.Timeout(timeout_s, connect=min(timeout_s, 5.0)),
            transport=transport,
        )

    def close(self) -> None:
        self.client.close()

    def claim(self) -> ClaimedRun | None:
        """The next queued run, now this worker's, or None when nothing is queued."""
        body = self._json("POST", "/api/worker/claim", {"worker_id": self.worker_id})
        run = body.get("run")
        return None if run is None else ClaimedRun.from_json(run)

    def heartbeat(self, run_id: int, attempt: int) -> bool:
        """Renews the lease; True when the backend asks the run to stop (cancel)."""
        body = self._json(
            "POST",
            f"/api/worker/runs/{run_id}/heartbeat",
            {"attempt": attempt, "worker_id": self.worker_id},
        )
        return bool(body.get("cancel", False))

    def report(
        self,
        run_id: int,
        attempt: int,
        points: list[dict[str, Any]],
        frames: list[dict[str, Any]],
    ) -> bool:
        """Sends metric points and trajectories; True when the backend asks for a cancel."""
        body = self._json(
            "POST",
            f"/api/worker/runs/{run_id}/report",
            {"attempt": attempt, "points": points, "frames": frames},
        )
        return bool(body.get("cancel", False))

    def upload_checkpoint(self, run_id: int, attempt: int, episode: int, path: Path) -> None:
        """PUTs the checkpoint file's bytes, streamed, with its length."""
        with path.open("rb") as content:
            self._send(
                "PUT",
                f"/api/worker/runs/{run_id}/checkpoint",
                params={"attempt": attempt, "episode": episode},
                content=content,
                headers={"Content-Type": "application/octet-stream"},
            )

    def download_checkpoint(self, run_id: int, dest: Path) -> bool:
        """Writes the run's stored checkpoint to ``dest``; False when the backend has none."""
        tmp = dest.with_name(dest.name + ".download")
        try:
            with self.client.stream("GET", f"/api/worker/runs/{run_id}/checkpoint") as response:
                if response.status_code == 404:
                    return False
                raise_for(response, "GET checkpoint")
                with tmp.open("wb") as out:
                    for chunk in response.iter_bytes():
                        out.write(chunk)
        except httpx.TransportError as err:
            raise TransientError(f"GET checkpoint: {describe(err)}") from err
        tmp.replace(dest)
        return True

    def finish(
        self,
        run_id: int,
        attempt: int,
        status: str,
        reason: str,
        retryable: bool,
        summary: dict[str, Any],
    ) -> None:
        """Ends the attempt: status "succeeded" or "failed"."""
        self._json(
            "POST",
            f"/api/worker/runs/{run_id}/finish",
            {
                "attempt": attempt,
                "status": status,
                "reason": reason,
                "retryable": retryable,
                "summary": summary,
            },
        )

    def _json(self, method: str, path: str, body: dict[str, Any]) -> dict[str, Any]:
        response = self._send(
            method,
            path,
            content=dumps(body).encode(),
            headers={"Content-Type": "application/json"},
        )
        try:
            answer = response.json()
        except ValueError as err:
            raise TransientError(f"{method} {path}: the answer is not JSON: {err}") from err
        if not isinstance(answer, dict):
            raise TransientError(f"{method} {path}: expected a JSON object, got {answer!r:.100}")
        return answer

    def _send(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        try:
            response = self.client.request(method, path, **kwargs)
        except httpx.TransportError as err:
            raise TransientError(f"{method} {path}: {describe(err)}") from err
        raise_for(response, f"{method} {path}")
        return response


def raise_for(response: httpx.Response, what: str) -> None:
    """Raises the ApiError that fits a non-2xx answer."""
    code = response.status_code
    if code < 300:
        return
    try:
        response.read()
        detail = response.text[:300]
    except httpx.HTTPError:
        detail = ""
    message = f"{what}: HTTP {code} {detail}".rstrip()
    if code == 409:
        raise StaleAttemptError(message)
    if code in (401, 403):
        raise TokenRefusedError(message)
    if code >= 500 or code in (408, 429):
        raise TransientError(message)
    raise RequestRejectedError(message)


def describe(err: httpx.TransportError) -> str:
    """A transport error in words ("connection refused", "timed out", ...)."""
    text = str(err) or type(err).__name__
    if isinstance(err, httpx.TimeoutException):
        return f"timed out ({text})"
    return text

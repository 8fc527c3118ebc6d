"""The viewer's side of the backend's API: HTTP reads and a run's live WebSocket.

Every answer the viewer cannot use becomes an :class:`ApiError` whose text says what to do
(a wrong token, a run that does not exist, a server that is not there). The token travels in
the ``Authorization`` header on both channels, never in a URL, so no access log holds it.
"""

import json
from collections.abc import AsyncIterator, Sequence
from typing import Any
from urllib.parse import urlsplit, urlunsplit

import httpx
import websockets.asyncio.client

LIVE_MAX_MESSAGE = 64 * 2**20  # a whole episode of 64 UAVs x 1,000 steps fits


class ApiError(Exception):
    """The backend could not answer what the viewer asked; the text is for the user."""


class NotFoundError(ApiError):
    """The API answered 404: no such run or episode (or not visible to this token)."""


def _detail(response: httpx.Response) -> str:
    try:
        detail = response.json().get("detail")
    except (ValueError, AttributeError):
        detail = None
    return str(detail) if detail else response.reason_phrase


class Api:
    """A synchronous HTTP client of one backend, with one token (admin or share link)."""

    def __init__(self, base_url: str, token: str, timeout: float = 15.0) -> None:
        parts = urlsplit(base_url.rstrip("/"))
        if parts.scheme not in ("http", "https") or not parts.netloc:
            raise ApiError(
                f"--api: expected an http(s) URL like http://127.0.0.1:8000, got {base_url!r}"
            )
        self.base_url = urlunsplit((parts.scheme, parts.netloc, parts.path, "", ""))
        self._token = token
        self._http = httpx.Client(
            base_url=self.base_url, headers=self.headers, timeout=timeout, follow_redirects=False
        )

    @property
    def headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self._token}"}

    def close(self) -> None:
        self._http.close()

    def get(self, path: str, **params: Any) -> Any:
        """GET ``path`` and decode its JSON, or raise an :class:`ApiError` that says why not."""
        query = {k: v for k, v in params.items() if v is not None}
        try:
            response = self._http.get(path, params=query)
        except httpx.HTTPError as error:
            raise ApiError(
                f"cannot reach the swarmdeck API at {self.base_url} ({error.__class__.__name__}: "
                f"{error}); is `swarmdeck serve` running there? (--api URL)"
            ) from None
        if response.status_code == 401:
            raise ApiError(
                f"the API at {self.base_url} refused the token (401: {_detail(response)}); "
                "pass the token `swarmdeck serve` printed, or a share link's token, with "
                "--token or SWARMDECK_TOKEN"
            )
        if response.status_code == 403:
            raise ApiError(
                f"this token may not read runs (403: {_detail(response)}); use the admin "
                "token or a share link's token, not the worker token"
            )
        if response.status_code == 404:
            raise NotFoundError(f"{path} not found (404: {_detail(response)})")
        if response.status_code >= 400:
            raise ApiError(
                f"GET {self.base_url}{path} answered {response.status_code}: {_detail(response)}"
            )
        try:
            return response.json()
        except ValueError:
            raise ApiError(
                f"GET {self.base_url}{path} did not answer JSON; is {self.base_url} a "
                "swarmdeck server?"
            ) from None

    # ------------------------------------------------------------------ the dashboard's link
    def announce(self, run_id: int, url: str | None) -> bool:
        """Tell the backend where this viewer listens (None: that it stopped), so that the
        dashboard's run page links to it. Only the admin token may; a share link's token is
        refused (403) and the viewer simply goes unlinked. True when the backend took it."""
        try:
            if url is None:
                response = self._http.delete(f"/api/runs/{run_id}/viewer")
            else:
                response = self._http.put(f"/api/runs/{run_id}/viewer", json={"url": url})
        except httpx.HTTPError:
            return False
        return response.status_code == 204

    # ------------------------------------------------------------------ reads
    def run(self, run_id: int) -> dict[str, Any]:
        """RunDetail: the run, its resolved config and its transitions."""
        try:
            run: dict[str, Any] = self.get(f"/api/runs/{run_id}")
        except NotFoundError:
            raise NotFoundError(
                f"run {run_id} does not exist on {self.base_url} (or this share link's token "
                "may not see it); `GET /api/runs` lists the runs"
            ) from None
        return run

    def runs(self, limit: int = 100) -> list[dict[str, Any]]:
        """The newest runs this token may see (RunOut)."""
        page: dict[str, Any] = self.get("/api/runs", limit=limit)
        items: list[dict[str, Any]] = page.get("items", [])
        return items

    def metrics(self, run_id: int, series: Sequence[str], max_points: int = 2000) -> dict[str, Any]:
        """``series`` name -> {step, value, points}, downsampled on the server."""
        out: dict[str, Any] = self.get(
            f"/api/runs/{run_id}/metrics", series=",".join(series), max_points=max_points
        )
        return dict(out.get("series", {}))

    def trajectories(
        self, run_id: int, *, episode: int | None = None, last: int | None = None
    ) -> dict[str, Any]:
        """{episodes: every stored episode number, trajectories: [{episode, frames}]}."""
        out: dict[str, Any] = self.get(
            f"/api/runs/{run_id}/trajectories", episode=episode, last=last
        )
        return out

    # ------------------------------------------------------------------ live
    def live_url(self, run_id: int) -> str:
        parts = urlsplit(self.base_url)
        scheme = "wss" if parts.scheme == "https" else "ws"
        return urlunsplit((scheme, parts.netloc, f"{parts.path}/api/runs/{run_id}/live", "", ""))

    async def live(self, run_id: int) -> AsyncIterator[dict[str, Any]]:
        """The run's live messages, one at a time: first ``hello``, then each message of each
        batch (``points``, ``frames``, ``status``; one may carry ``dropped``). Ends when the
        server closes the stream; connection errors propagate (the caller reconnects)."""
        async with websockets.asyncio.client.connect(
            self.live_url(run_id),
            additional_headers=self.headers,
            max_size=LIVE_MAX_MESSAGE,
            open_timeout=15,
            ping_interval=20,
        ) as stream:
            async for raw in stream:
                message = json.loads(raw)
                if message.get("type") == "batch":
                    for item in message.get("messages", []):
                        yield item
                else:
                    yield message

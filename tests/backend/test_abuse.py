"""Bad input and abuse: each refused with a 4xx naming the field, nothing created or lost."""

import secrets
import time
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update
from starlette.websockets import WebSocketDisconnect

from backend.limits import nesting_depth
from backend.live import Hub, Subscriber
from db.models import ShareLink
from tests.backend.conftest import TINY, USER, WORKER
from tests.support import run_coroutine

JSON = {**USER, "Content-Type": "application/json"}


def totals(client: TestClient) -> tuple[int, int]:
    runs = client.get("/api/runs", headers=USER).json()["total"]
    experiments = client.get("/api/experiments", headers=USER).json()["total"]
    return runs, experiments


def experiment(client: TestClient) -> dict[str, Any]:
    body = {"name": "kept", "algos": ["maddpg"], "seeds": [0], "config": TINY}
    created: dict[str, Any] = client.post("/api/experiments", json=body, headers=USER).json()
    return created


def test_json_nested_ten_thousand_deep_is_422(client: TestClient) -> None:
    before = totals(client)
    for opening, closing in (("[", "]"), ('{"a":', "}")):
        body = '{"algo": "maddpg", "config": {"x": ' + opening * 10_000 + "1" + closing * 10_000
        body += "}}"
        response = client.post("/api/runs", content=body, headers=JSON)
        assert response.status_code == 422
        assert response.json()["detail"][0]["loc"] == ["body"]
        assert "nested" in response.json()["detail"][0]["msg"]
    assert totals(client) == before


def test_nesting_depth_skips_strings() -> None:
    assert nesting_depth(b'{"a": "[[[[{{{{", "b": [1, [2]]}') == 3
    assert nesting_depth(b'["\\"[[[", []]') == 2


def test_ten_million_item_list_is_413(client: TestClient) -> None:
    body = b'{"algo": "maddpg", "config": {"x": [' + b"0," * 10_000_000 + b"0]}}"
    assert client.post("/api/runs", content=body, headers=JSON).status_code == 413
    assert totals(client) == (0, 0)


TRAVERSALS = [
    "../etc",
    "..\\etc",
    "%2e%2e%2f",
    "%252e%252e%252f",
    "a\x00b",
    "/abs",
    ".",
    "..",
    "a/b",
    "a\nb",
    "<script>",
]


@pytest.mark.parametrize("name", TRAVERSALS)
def test_path_tricks_in_names_are_422_naming_the_field(client: TestClient, name: str) -> None:
    body = {"name": name, "algos": ["maddpg"], "seeds": [0], "config": TINY}
    response = client.post("/api/experiments", json=body, headers=USER)
    assert response.status_code == 422
    assert ["body", "name"] in [e["loc"] for e in response.json()["detail"]]
    worker = client.post("/api/worker/claim", json={"worker_id": name}, headers=WORKER)
    assert worker.status_code == 422
    assert totals(client) == (0, 0)


@pytest.mark.parametrize(
    "path",
    [  # encoded: a client normalises a literal ../ away before it is sent
        "..%2F..%2Fetc%2Fpasswd",
        "%2e%2e%2f%2e%2e%2f",
        "%252e%252e%252f",
        "1%00",
        "..%5C..%5Cwin.ini",
    ],
)
def test_path_tricks_in_ids_are_4xx(client: TestClient, path: str) -> None:
    kept = experiment(client)
    for route in (f"/api/runs/{path}", f"/api/experiments/{path}", f"/api/runs/{path}/metrics"):
        response = client.get(route, headers=USER)
        assert 400 <= response.status_code < 500, (route, response.status_code)
    assert client.delete(f"/api/runs/{path}", headers=USER).status_code in (404, 405, 422)
    assert client.get(f"/assets/{path}").status_code in (404, 503)
    assert client.get(f"/api/experiments/{kept['id']}", headers=USER).status_code == 200


def test_static_files_stay_inside_the_build_folder(client: TestClient) -> None:
    for path in (
        "/..%2F..%2Fpyproject.toml",
        "/%2e%2e/%2e%2e/pyproject.toml",
        "/../pyproject.toml",
    ):
        response = client.get(path)
        assert "swarmdeck" not in response.text or "<!doctype html>" in response.text.lower()
        assert "[project]" not in response.text


def test_expired_share_token_is_refused(client: TestClient) -> None:
    kept = experiment(client)
    link = client.post(
        f"/api/experiments/{kept['id']}/share", json={"expires_in_s": 3600}, headers=USER
    ).json()
    share = {"Authorization": f"Bearer {link['token']}"}
    assert link["expires_at"] > time.time()
    assert client.get(f"/api/experiments/{kept['id']}", headers=share).status_code == 200
    db = client.app.state.db  # type: ignore[attr-defined]
    with db.write() as session:
        session.execute(update(ShareLink).values(expires_at=time.time() - 1))
    assert client.get(f"/api/experiments/{kept['id']}", headers=share).status_code == 401
    assert client.get(f"/s/{link['token']}").status_code == 404
    bad = client.post(
        f"/api/experiments/{kept['id']}/share", json={"expires_in_s": 1}, headers=USER
    )
    assert bad.status_code == 422
    assert ["body", "expires_in_s"] in [e["loc"] for e in bad.json()["detail"]]


def test_share_page_of_unknown_or_revoked_link_is_404(client: TestClient) -> None:
    kept = experiment(client)
    link = client.post(f"/api/experiments/{kept['id']}/share", headers=USER).json()
    assert client.get(f"/s/{link['token']}").status_code in (200, 503)  # page, or "not built"
    client.delete(f"/api/experiments/{kept['id']}/share/{link['token']}", headers=USER)
    assert client.get(f"/s/{link['token']}").status_code == 404
    assert client.get(f"/s/{secrets.token_urlsafe(32)}").status_code == 404


def test_share_token_of_another_experiment_sees_nothing_of_this_one(client: TestClient) -> None:
    mine, theirs = experiment(client), experiment(client)
    link = client.post(f"/api/experiments/{theirs['id']}/share", headers=USER).json()
    share = {"Authorization": f"Bearer {link['token']}"}
    assert client.get(f"/api/experiments/{mine['id']}", headers=share).status_code == 404
    assert client.get(f"/api/runs/{mine['runs'][0]['id']}", headers=share).status_code == 404
    listed = client.get("/api/runs", params={"experiment_id": mine["id"]}, headers=share)
    assert listed.status_code == 404


@pytest.mark.slow
# SQLite only: the limiter refuses before any database read (all but the first 30 guesses),
# so the 10,000 requests through PostgreSQL would test nothing more, at 45 s of the suite.
@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_ten_thousand_guessed_share_tokens_never_hit_and_are_rate_limited(
    client: TestClient,
) -> None:
    kept = experiment(client)
    client.post(f"/api/experiments/{kept['id']}/share", headers=USER)
    # The limiter's clock stands still, so that the guesses all fall in one window however
    # long a loaded machine takes to send them.
    now = [1000.0]
    limiter = client.app.state.ctx.limiter  # type: ignore[attr-defined]
    limiter.clock = lambda: now[0]

    def guess() -> int:
        header = {"Authorization": f"Bearer {secrets.token_urlsafe(32)}"}
        code: int = client.get(f"/api/experiments/{kept['id']}", headers=header).status_code
        return code

    codes: dict[int, int] = {}
    for _ in range(10_000):
        code = guess()
        codes[code] = codes.get(code, 0) + 1
    assert set(codes) == {401, 429}
    assert codes[401] == limiter.limit == 30  # per address per minute; the rest refused unread
    assert client.get(f"/s/{secrets.token_urlsafe(32)}").status_code == 429
    now[0] += 59.0
    assert guess() == 429  # still inside the minute
    now[0] += 1.5
    assert guess() == 401  # a minute on, guesses are read (and refused) again


def test_too_many_live_connections_per_token_are_refused(client: TestClient) -> None:
    kept = experiment(client)
    url = f"/api/experiments/{kept['id']}/live?token={USER['Authorization'].split()[1]}"
    limit = client.app.state.settings.max_sockets_per_token  # type: ignore[attr-defined]
    sockets = [client.websocket_connect(url) for _ in range(limit)]
    opened = [s.__enter__() for s in sockets]
    try:
        for socket in opened:
            assert socket.receive_json()["type"] == "hello"
        with pytest.raises(WebSocketDisconnect) as refused, client.websocket_connect(url) as extra:
            extra.receive_json()
        assert refused.value.code == 4429
    finally:
        for socket in sockets:
            socket.__exit__(None, None, None)
    with client.websocket_connect(url) as again:  # the slots were given back
        assert again.receive_json()["type"] == "hello"


def test_a_subscriber_that_never_reads_holds_a_bounded_queue() -> None:
    subscriber = Subscriber(frozenset({"run:1"}), limit=8)
    for step in range(10_000):
        subscriber.offer({"type": "points", "step": step})
    assert len(subscriber.messages) == 8
    assert subscriber.dropped == 10_000 - 8
    assert [m["step"] for m in subscriber.messages] == list(range(9_992, 10_000))  # the newest


def test_hub_delivers_only_to_matching_topics() -> None:
    import asyncio

    async def scenario() -> tuple[list[Any], list[Any]]:
        hub = Hub()
        hub.bind(asyncio.get_running_loop())
        run, other = hub.subscribe({"run:1"}), hub.subscribe({"run:2"})
        hub.publish({"run:1", "experiment:5"}, {"type": "points"})
        batch = await asyncio.wait_for(run.next_batch(), 1)
        await asyncio.sleep(0.01)
        return batch, list(other.messages)

    batch, others = run_coroutine(scenario())
    assert batch == [{"type": "points"}]
    assert others == []

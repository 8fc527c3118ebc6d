"""Every route, success and failure, on SQLite and on PostgreSQL."""

import json
import time
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update
from starlette.websockets import WebSocketDisconnect

from db.models import ShareLink
from tests.backend.conftest import TINY, USER, WORKER


def new_run(client: TestClient, **fields: Any) -> dict[str, Any]:
    body = {"algo": "maddpg", "scenario": "3a2o", "seed": 0, "config": dict(TINY), **fields}
    response = client.post("/api/runs", json=body, headers=USER)
    assert response.status_code == 201, response.text
    result: dict[str, Any] = response.json()
    return result


def claim(client: TestClient) -> dict[str, Any]:
    response = client.post("/api/worker/claim", json={"worker_id": "w-1"}, headers=WORKER)
    assert response.status_code == 200, response.text
    run: dict[str, Any] = response.json()["run"]
    return run


def report(client: TestClient, run_id: int, attempt: int, steps: range, **extra: Any) -> Any:
    points = [{"step": s, "values": {"reward": float(s), "tec": 0.0}} for s in steps]
    return client.post(
        f"/api/worker/runs/{run_id}/report",
        json={"attempt": attempt, "points": points, **extra},
        headers=WORKER,
    )


def test_health_needs_no_token(client: TestClient) -> None:
    response = client.get("/api/health")
    assert response.status_code == 200
    assert response.json()["status"] == "ok"


PROTECTED = [
    ("GET", "/api/runs", None),
    ("POST", "/api/runs", {"algo": "maddpg"}),
    ("GET", "/api/runs/1", None),
    ("POST", "/api/runs/1/cancel", None),
    ("POST", "/api/runs/1/retry", None),
    ("DELETE", "/api/runs/1", None),
    ("GET", "/api/runs/1/metrics", None),
    ("GET", "/api/runs/1/metrics.csv", None),
    ("GET", "/api/runs/1/metrics.json", None),
    ("GET", "/api/runs/1/trajectories", None),
    ("GET", "/api/experiments", None),
    ("POST", "/api/experiments", {"name": "x", "algos": ["maddpg"], "seeds": [0]}),
    ("GET", "/api/experiments/1", None),
    ("POST", "/api/experiments/1/share", None),
    ("DELETE", "/api/experiments/1/share/abc", None),
    ("GET", "/api/experiments/1/shares", None),
    ("DELETE", "/api/experiments/1/shares/1", None),
    ("GET", "/api/schema", None),
    ("POST", "/api/worker/claim", {"worker_id": "w"}),
    ("POST", "/api/worker/runs/1/heartbeat", {"attempt": 1, "worker_id": "w"}),
    ("POST", "/api/worker/runs/1/report", {"attempt": 1}),
    ("POST", "/api/worker/runs/1/finish", {"attempt": 1, "status": "failed"}),
    ("GET", "/api/worker/runs/1/checkpoint", None),
]


@pytest.mark.parametrize(("method", "path", "body"), PROTECTED)
def test_missing_or_wrong_token_is_401(
    client: TestClient, method: str, path: str, body: Any
) -> None:
    for headers in ({}, {"Authorization": "Bearer not-a-token"}, {"Authorization": "Basic x"}):
        response = client.request(method, path, json=body, headers=headers)
        assert response.status_code == 401, (headers, response.text)


def test_create_get_list_runs(client: TestClient) -> None:
    first = new_run(client, seed=1)
    second = new_run(client, algo="cmd-maddpg", seed=2)
    assert first["status"] == "queued"
    assert first["total_episodes"] == TINY["episodes"]
    detail = client.get(f"/api/runs/{first['id']}", headers=USER).json()
    assert detail["resolved_config"]["env"]["n_uavs"] == 3
    assert detail["resolved_config"]["algo"]["batch_size"] == TINY["batch_size"]
    assert [e["to_status"] for e in detail["events"]] == ["queued"]
    page = client.get("/api/runs", headers=USER).json()
    assert page["total"] == 2
    assert [r["id"] for r in page["items"]] == [second["id"], first["id"]]  # newest first
    only = client.get("/api/runs", params={"algo": "cmd-maddpg"}, headers=USER).json()
    assert [r["id"] for r in only["items"]] == [second["id"]]
    paged = client.get("/api/runs", params={"limit": 1, "offset": 1}, headers=USER).json()
    assert [r["id"] for r in paged["items"]] == [first["id"]]
    assert client.get("/api/runs", params={"status": "running"}, headers=USER).json()["total"] == 0


def test_unknown_ids_are_404(client: TestClient) -> None:
    for path in ("/api/runs/999", "/api/experiments/999", "/api/runs/999/metrics"):
        assert client.get(path, headers=USER).status_code == 404
    assert client.post("/api/runs/999/cancel", headers=USER).status_code == 404
    assert client.delete("/api/runs/999", headers=USER).status_code == 404
    assert client.post("/api/experiments/999/share", headers=USER).status_code == 404
    body = {"algo": "maddpg", "config": TINY, "experiment_id": 999}
    assert client.post("/api/runs", json=body, headers=USER).status_code == 404


BAD_CONFIGS = [
    ({"n_uavs": 10**9}, "n_uavs"),
    ({"n_uavs": 1e9}, "n_uavs"),
    ({"episodes": 10**12}, "episodes"),
    ({"actor_lr": "0.01"}, "actor_lr"),
    ({"n_envs": True}, "n_envs"),
    ({"n_envs": -4}, "n_envs"),
    ({"no_such_field": 1}, "no_such_field"),
    ({"reward_mode": "selfish"}, "reward_mode"),
    ({"shield_fade": 0.5}, "shield_fade"),  # needs the environment's threat_shield
    ({"shield_imitation": 1.0}, "shield_imitation"),
    ({"planner_imitation": -1.0}, "planner_imitation"),
    ({"planner_imitation_filter": False}, "planner_imitation_filter"),  # needs a weight
    ({"planner_imitation_zone_trust": 0.1}, "planner_imitation_zone_trust"),  # needs a weight
    ({"planner_imitation_zone_pure": True}, "planner_imitation_zone_pure"),  # needs the trust
    ({"planner_imitation_zone_weight": 5.0}, "planner_imitation_zone_weight"),  # the trust too
    ({"planner_imitation_assignment": "env"}, "planner_imitation_assignment"),  # a weight
    ({"planner_imitation_steps": 3}, "planner_imitation_steps"),  # needs a weight
    ({"shared_critic": True, "twin_critics": True}, "shared_critic"),  # a rule across fields
    ({"episodes": 9_000_000, "max_steps": 500}, "episodes"),  # over the cost quota
]


@pytest.mark.parametrize(("config", "field"), BAD_CONFIGS)
def test_invalid_config_is_422_naming_the_field_and_creates_nothing(
    client: TestClient, config: dict[str, Any], field: str
) -> None:
    response = client.post("/api/runs", json={"algo": "maddpg", "config": config}, headers=USER)
    assert response.status_code == 422, response.text
    locations = [e["loc"] for e in response.json()["detail"]]
    assert ["body", "config", field] in locations
    assert field in response.text
    grid = {"name": "grid", "algos": ["maddpg", "cmd-maddpg"], "seeds": [0, 1], "config": config}
    assert client.post("/api/experiments", json=grid, headers=USER).status_code == 422
    assert client.get("/api/runs", headers=USER).json()["total"] == 0
    assert client.get("/api/experiments", headers=USER).json()["total"] == 0


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_numbers_are_refused(client: TestClient, literal: str) -> None:
    raw = f'{{"algo": "maddpg", "config": {{"actor_lr": {literal}}}}}'
    response = client.post(
        "/api/runs", content=raw, headers={**USER, "Content-Type": "application/json"}
    )
    assert response.status_code == 422
    assert ["body", "config", "actor_lr"] in [e["loc"] for e in response.json()["detail"]]


def test_bad_top_level_fields_are_422(client: TestClient) -> None:
    for body, loc in (
        ({"algo": "dqn"}, ["body", "algo"]),
        ({"algo": "maddpg", "scenario": "99a9o"}, ["body", "scenario"]),
        ({"algo": "maddpg", "seed": -1}, ["body", "seed"]),
        ({"algo": "maddpg", "seed": "1"}, ["body", "seed"]),
        ({"algo": "maddpg", "colour": "red"}, ["body", "colour"]),
    ):
        response = client.post("/api/runs", json=body, headers=USER)
        assert response.status_code == 422, body
        assert loc in [e["loc"] for e in response.json()["detail"]], response.text


def test_experiment_is_a_grid_of_runs(client: TestClient) -> None:
    body = {
        "name": "MADDPG vs CMD-MADDPG",
        "scenario": "3a2o",
        "algos": ["maddpg", "cmd-maddpg"],
        "seeds": [0, 1, 2],
        "config": TINY,
    }
    response = client.post("/api/experiments", json=body, headers=USER)
    assert response.status_code == 201
    experiment = response.json()
    pairs = sorted((r["algo"], r["seed"]) for r in experiment["runs"])
    assert pairs == sorted((a, s) for a in ("maddpg", "cmd-maddpg") for s in (0, 1, 2))
    got = client.get(f"/api/experiments/{experiment['id']}", headers=USER).json()
    assert len(got["runs"]) == 6
    listed = client.get("/api/experiments", headers=USER).json()
    assert [e["id"] for e in listed["items"]] == [experiment["id"]]
    runs = client.get("/api/runs", params={"experiment_id": experiment["id"]}, headers=USER)
    assert runs.json()["total"] == 6
    for bad in ({**body, "name": "../etc"}, {**body, "seeds": [0, 0]}, {**body, "algos": []}):
        assert client.post("/api/experiments", json=bad, headers=USER).status_code == 422


def test_cancel_retry_delete(client: TestClient) -> None:
    run = new_run(client)
    cancelled = client.post(f"/api/runs/{run['id']}/cancel", headers=USER)
    assert cancelled.json()["status"] == "cancelled"
    assert client.post(f"/api/runs/{run['id']}/cancel", headers=USER).status_code == 409
    retried = client.post(f"/api/runs/{run['id']}/retry", headers=USER)
    assert retried.json()["status"] == "queued"
    assert client.post(f"/api/runs/{run['id']}/retry", headers=USER).status_code == 409
    claimed = claim(client)
    assert client.delete(f"/api/runs/{run['id']}", headers=USER).status_code == 409  # running
    client.post(f"/api/runs/{run['id']}/cancel", headers=USER)
    assert client.delete(f"/api/runs/{run['id']}", headers=USER).status_code == 204
    assert client.get(f"/api/runs/{run['id']}", headers=USER).status_code == 404
    # The cancelled attempt's writes are refused.
    assert report(client, run["id"], claimed["attempt"], range(2)).status_code in (404, 409)


def test_worker_flow_stores_points_frames_checkpoint_once(client: TestClient) -> None:
    run = new_run(client)
    claimed = claim(client)
    assert claimed["id"] == run["id"]
    assert claimed["attempt"] == 1
    assert claimed["checkpoint_episode"] is None
    assert claim(client) is None  # nothing else queued
    frames = [{"episode": 0, "frames": [{"uav_pos": [[0.0, 0.0]]}, {"uav_pos": [[0.1, 0.0]]}]}]
    first = report(client, run["id"], 1, range(3), frames=frames)
    assert first.json()["stored"] == 6  # 3 steps x 2 series
    again = report(client, run["id"], 1, range(3), frames=frames)  # a re-sent batch
    assert again.json()["stored"] == 0
    beat = client.post(
        f"/api/worker/runs/{run['id']}/heartbeat",
        json={"attempt": 1, "worker_id": "w-1"},
        headers=WORKER,
    )
    assert beat.status_code == 200
    ahead = client.put(
        f"/api/worker/runs/{run['id']}/checkpoint",
        params={"attempt": 1, "episode": 5},
        content=b"x" * 10,
        headers={**WORKER, "Content-Type": "application/octet-stream"},
    )
    assert ahead.status_code == 409  # ahead of the points that arrived
    upload = client.put(
        f"/api/worker/runs/{run['id']}/checkpoint",
        params={"attempt": 1, "episode": 3},
        content=b"weights" * 100,
        headers={**WORKER, "Content-Type": "application/octet-stream"},
    )
    assert upload.status_code == 201, upload.text
    down = client.get(f"/api/worker/runs/{run['id']}/checkpoint", headers=WORKER)
    assert down.content == b"weights" * 100
    assert client.get(f"/api/worker/runs/{run['id']}/checkpoint", headers=USER).status_code == 403
    finish = client.post(
        f"/api/worker/runs/{run['id']}/finish",
        json={"attempt": 1, "status": "succeeded", "summary": {"wall_s": 1.0}},
        headers=WORKER,
    )
    assert finish.json()["status"] == "succeeded"
    detail = client.get(f"/api/runs/{run['id']}", headers=USER).json()
    assert [e["to_status"] for e in detail["events"]] == ["queued", "running", "succeeded"]
    assert detail["episodes_done"] == 3
    assert detail["checkpoint_episode"] == 3
    metrics = client.get(f"/api/runs/{run['id']}/metrics", headers=USER).json()["series"]
    assert metrics["reward"]["step"] == [0, 1, 2]
    assert metrics["reward"]["value"] == [0.0, 1.0, 2.0]
    csv_text = client.get(f"/api/runs/{run['id']}/metrics.csv", headers=USER).text
    assert csv_text.splitlines()[0] == "episode,reward,tec"
    assert len(csv_text.splitlines()) == 4
    full = client.get(f"/api/runs/{run['id']}/metrics.json", headers=USER).json()
    assert full["series"]["tec"]["value"] == [0.0, 0.0, 0.0]
    played = client.get(f"/api/runs/{run['id']}/trajectories", headers=USER).json()
    assert played["episodes"] == [0]
    assert played["trajectories"][0]["frames"][1] == {"uav_pos": [[0.1, 0.0]]}
    assert (
        client.get(
            f"/api/runs/{run['id']}/trajectories", params={"episode": 7}, headers=USER
        ).status_code
        == 404
    )
    # Writes after the end are refused.
    assert report(client, run["id"], 1, range(3, 4)).status_code == 409


def test_failed_attempts_requeue_until_the_limit(client: TestClient) -> None:
    run = new_run(client)
    for attempt in (1, 2, 3):
        claimed = claim(client)
        assert claimed["attempt"] == attempt
        done = client.post(
            f"/api/worker/runs/{run['id']}/finish",
            json={"attempt": attempt, "status": "failed", "reason": "boom", "retryable": True},
            headers=WORKER,
        ).json()
        assert done["status"] == ("queued" if attempt < 3 else "failed")
    assert claim(client) is None
    detail = client.get(f"/api/runs/{run['id']}", headers=USER).json()
    assert "boom" in detail["reason"]
    assert "after 3 attempts" in detail["reason"]


def test_downsampling_keeps_the_extremes(client: TestClient) -> None:
    run = new_run(client, config={**TINY, "episodes": 5000})
    claim(client)
    values = [0.0] * 5000
    values[1234], values[4321] = 99.0, -99.0
    points = [{"step": s, "values": {"reward": v}} for s, v in enumerate(values)]
    for start in range(0, 5000, 1000):
        client.post(
            f"/api/worker/runs/{run['id']}/report",
            json={"attempt": 1, "points": points[start : start + 1000]},
            headers=WORKER,
        )
    series = client.get(
        f"/api/runs/{run['id']}/metrics",
        params={"series": "reward", "max_points": 100},
        headers=USER,
    ).json()
    reward = series["series"]["reward"]
    assert reward["points"] == 5000
    assert len(reward["value"]) <= 100
    assert max(reward["value"]) == 99.0
    assert min(reward["value"]) == -99.0
    assert 1234 in reward["step"]
    assert 4321 in reward["step"]


def test_share_token_reads_its_experiment_and_cannot_write(client: TestClient) -> None:
    body = {"name": "shared", "algos": ["maddpg"], "seeds": [0], "config": TINY}
    experiment = client.post("/api/experiments", json=body, headers=USER).json()
    other = new_run(client)
    link = client.post(f"/api/experiments/{experiment['id']}/share", headers=USER).json()
    assert link["url"].endswith(f"/s/{link['token']}")
    assert len(link["token"]) >= 43  # 256 random bits
    share = {"Authorization": f"Bearer {link['token']}"}
    assert client.get(f"/api/experiments/{experiment['id']}", headers=share).status_code == 200
    run_id = experiment["runs"][0]["id"]
    assert client.get(f"/api/runs/{run_id}", headers=share).status_code == 200
    assert client.get(f"/api/runs/{run_id}/metrics", headers=share).status_code == 200
    assert client.get(f"/api/runs/{other['id']}", headers=share).status_code == 404
    listed = client.get("/api/runs", headers=share).json()
    assert [r["id"] for r in listed["items"]] == [run_id]
    assert client.get("/api/whoami", headers=share).json()["can_write"] is False
    writes = [
        ("POST", "/api/runs", {"algo": "maddpg", "config": TINY}),
        ("POST", f"/api/runs/{run_id}/cancel", None),
        ("POST", f"/api/runs/{run_id}/retry", None),
        ("DELETE", f"/api/runs/{run_id}", None),
        ("POST", "/api/experiments", body),
        ("POST", f"/api/experiments/{experiment['id']}/share", None),
        ("DELETE", f"/api/experiments/{experiment['id']}/share/{link['token']}", None),
        ("POST", "/api/worker/claim", {"worker_id": "w"}),
    ]
    for method, path, payload in writes:
        response = client.request(method, path, json=payload, headers=share)
        assert response.status_code == 403, (method, path, response.text)
    assert client.get(f"/api/runs/{run_id}", headers=USER).json()["status"] == "queued"
    revoked = client.delete(
        f"/api/experiments/{experiment['id']}/share/{link['token']}", headers=USER
    )
    assert revoked.status_code == 204
    assert client.get(f"/api/experiments/{experiment['id']}", headers=share).status_code == 401


def test_share_links_are_listed_and_revoked_by_id(client: TestClient) -> None:
    body = {"name": "shared", "algos": ["maddpg"], "seeds": [0], "config": TINY}
    experiment = client.post("/api/experiments", json=body, headers=USER).json()
    other = client.post("/api/experiments", json=body, headers=USER).json()
    shares = f"/api/experiments/{experiment['id']}/shares"
    assert client.get(shares, headers=USER).json() == {"items": []}
    forever = client.post(f"/api/experiments/{experiment['id']}/share", headers=USER).json()
    day = client.post(
        f"/api/experiments/{experiment['id']}/share",
        json={"expires_in_s": 86_400},
        headers=USER,
    ).json()
    listed = client.get(shares, headers=USER).json()["items"]
    assert [link["id"] for link in listed] == [day["id"], forever["id"]]  # newest first
    assert [link["active"] for link in listed] == [True, True]
    assert listed[0]["expires_at"] == day["expires_at"]
    assert listed[1]["expires_at"] is None
    assert "token" not in listed[0]  # only the hash is kept: the URL is shown once

    reader = {"Authorization": f"Bearer {forever['token']}"}
    assert client.get(shares, headers=reader).status_code == 403  # a share link lists none
    assert client.delete(f"{shares}/{day['id']}", headers=reader).status_code == 403
    # A link of another experiment, an unknown link, an unknown experiment: 404, and nothing
    # is revoked.
    assert (
        client.delete(
            f"/api/experiments/{other['id']}/shares/{forever['id']}", headers=USER
        ).status_code
        == 404
    )
    assert client.delete(f"{shares}/999999", headers=USER).status_code == 404
    assert client.get("/api/experiments/999999/shares", headers=USER).status_code == 404
    assert client.get(f"/api/experiments/{experiment['id']}", headers=reader).status_code == 200

    assert client.delete(f"{shares}/{forever['id']}", headers=USER).status_code == 204
    assert client.get(f"/api/experiments/{experiment['id']}", headers=reader).status_code == 401
    db = client.app.state.db  # type: ignore[attr-defined]
    with db.write() as session:  # the one-day link expires
        session.execute(
            update(ShareLink).where(ShareLink.id == day["id"]).values(expires_at=time.time() - 1)
        )
    listed = client.get(shares, headers=USER).json()["items"]
    assert [(link["revoked"], link["active"]) for link in listed] == [(False, False), (True, False)]
    bad = client.delete(f"{shares}/0", headers=USER)
    assert bad.status_code == 422
    assert ["path", "share_id"] in [e["loc"] for e in bad.json()["detail"]]


def test_tokens_keep_to_their_roles(client: TestClient) -> None:
    assert (
        client.post("/api/worker/claim", json={"worker_id": "w"}, headers=USER).status_code == 403
    )
    body = {"algo": "maddpg", "config": TINY}
    assert client.post("/api/runs", json=body, headers=WORKER).status_code == 403
    assert client.get("/api/runs", headers=WORKER).status_code == 403


def test_body_limit_and_content_type(client: TestClient) -> None:
    huge = json.dumps({"algo": "maddpg", "config": {"x" * 10: "y" * 300_000}})
    response = client.post(
        "/api/runs", content=huge, headers={**USER, "Content-Type": "application/json"}
    )
    assert response.status_code == 413

    def chunks() -> Any:
        for _ in range(100):
            yield b" " * 10_000

    chunked = client.post(
        "/api/runs", content=chunks(), headers={**USER, "Content-Type": "application/json"}
    )
    assert chunked.status_code == 413
    form = client.post(
        "/api/runs",
        content="algo=maddpg",
        headers={**USER, "Content-Type": "application/x-www-form-urlencoded"},
    )
    assert form.status_code == 415
    assert client.get("/api/runs", headers=USER).json()["total"] == 0


def test_live_websocket_pushes_points_and_checks_origin(client: TestClient) -> None:
    run = new_run(client)
    url = f"/api/runs/{run['id']}/live?token={USER['Authorization'].split()[1]}"
    with client.websocket_connect(url) as socket:
        hello = socket.receive_json()
        assert hello["type"] == "hello"
        assert hello["run"]["id"] == run["id"]
        claim(client)
        report(client, run["id"], 1, range(2))
        seen: list[dict[str, Any]] = []
        while not any(m["type"] == "points" for m in seen):
            seen += socket.receive_json()["messages"]
        points = next(m for m in seen if m["type"] == "points")
        assert [p["step"] for p in points["points"]] == [0, 1]
    for path, headers, code in (
        (url, {"Origin": "http://evil.example"}, 4403),
        (url.split("?")[0] + "?token=wrong", {}, 4401),
        (url.replace(f"/runs/{run['id']}/", "/runs/999/"), {}, 4404),
    ):
        with (
            pytest.raises(WebSocketDisconnect) as refused,
            client.websocket_connect(path, headers=headers) as socket,
        ):
            socket.receive_json()
        assert refused.value.code == code


def test_schema_route_lists_fields_with_bounds(client: TestClient) -> None:
    schema = client.get("/api/schema", headers=USER).json()
    assert schema["env"]["properties"]["n_uavs"]["maximum"] == 64
    assert schema["algos"]["maddpg"]["properties"]["batch_size"]["default"] == 1024
    assert set(schema["scenarios"]) == {"3a2o", "5a5o", "7a5o", "10a5o"}


def test_a_viewer_registers_its_link_on_the_run(client: TestClient) -> None:
    run = new_run(client)
    path = f"/api/runs/{run['id']}/viewer"
    assert client.get(f"/api/runs/{run['id']}", headers=USER).json()["viewer_url"] is None
    assert client.put(path, json={"url": "http://127.0.0.1:8080"}, headers=USER).status_code == 204
    assert client.get(f"/api/runs/{run['id']}", headers=USER).json()["viewer_url"] == (
        "http://127.0.0.1:8080"
    )
    for bad in ("javascript:alert(1)", "http://127.0.0.1:8080/<x>", "ftp://x"):
        response = client.put(path, json={"url": bad}, headers=USER)
        assert response.status_code == 422
        assert ["body", "url"] in [e["loc"] for e in response.json()["detail"]]
    body = {"name": "shared", "algos": ["maddpg"], "seeds": [0], "config": TINY}
    experiment = client.post("/api/experiments", json=body, headers=USER).json()
    link = client.post(f"/api/experiments/{experiment['id']}/share", headers=USER).json()
    share = {"Authorization": f"Bearer {link['token']}"}
    shared_path = f"/api/runs/{experiment['runs'][0]['id']}/viewer"
    assert client.put(shared_path, json={"url": "http://x:1"}, headers=share).status_code == 403
    assert (
        client.put("/api/runs/999/viewer", json={"url": "http://x:1"}, headers=USER).status_code
        == 404
    )
    assert client.delete(path, headers=USER).status_code == 204
    assert client.get(f"/api/runs/{run['id']}", headers=USER).json()["viewer_url"] is None

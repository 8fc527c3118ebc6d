"""The dashboard end to end: a real backend and worker, Debian's Chromium, the user's path.

Launch MADDPG vs CMD-MADDPG from the form (after the form and the server both refuse bad
values at the field), watch live points arrive and the UAVs move, open the comparison, export
it, create a share link and open it in a fresh browser context: the data is there, the write
controls are not, and writes with the link's token are refused; revoke it. Screenshots of every
step land in tests/frontend/artifacts/.
"""

import json
import re
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from playwright.sync_api import Browser, BrowserContext, Page, expect

from tests.frontend.conftest import ADMIN_TOKEN, TINY

EPISODES = 120
ADMIN = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
VIEWPORT = {"width": 1400, "height": 1000}
#: The comparison table's rows, in order (frontend/src/api/client.ts, TABLE_METRICS).
TABLE_METRICS = (
    "reward",
    "tec",
    "zone_steps",
    "uav_conflicts",
    "early_warnings",
    "capture_rate",
    "missed_by_zone",
    "capture_time",
    "path_length",
    "efficiency",
)


def new_context(browser: Browser) -> BrowserContext:
    context = browser.new_context(viewport=VIEWPORT)  # type: ignore[arg-type]
    context.set_default_timeout(30_000)
    return context


def console_errors(page: Page) -> list[str]:
    errors: list[str] = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    return errors


def wait_runs(url: str, ids: list[int], statuses: set[str], timeout: float) -> list[dict[str, Any]]:
    deadline = time.monotonic() + timeout
    while True:
        runs = [httpx.get(f"{url}/api/runs/{i}", headers=ADMIN).json() for i in ids]
        if all(r["status"] in statuses for r in runs):
            return runs
        assert time.monotonic() < deadline, [(r["id"], r["status"], r["reason"]) for r in runs]
        time.sleep(0.5)


def canvas_pixels(page: Page) -> str:
    return str(page.eval_on_selector("canvas.field", "c => c.toDataURL()"))


def test_launch_watch_compare_share(server: str, browser: Browser, artifacts: Path) -> None:
    admin = new_context(browser)
    admin.grant_permissions(["clipboard-read", "clipboard-write"], origin=server)
    page = admin.new_page()
    errors = console_errors(page)

    # The token comes from the fragment, is kept, and leaves the address bar.
    page.goto(f"{server}/#token={ADMIN_TOKEN}")
    expect(page.get_by_role("heading", name="No runs yet")).to_be_visible()
    assert "token" not in page.url
    assert page.evaluate("localStorage.getItem('swarmdeck.token')") == ADMIN_TOKEN
    page.screenshot(path=artifacts / "01-runs-empty.png")

    # The launch form, generated from the schema.
    page.get_by_role("link", name="Launch", exact=True).first.click()
    expect(page.get_by_role("heading", name="Launch")).to_be_visible()
    page.get_by_label("3a2o").check()
    page.locator("#exp-name").fill("e2e MADDPG vs CMD-MADDPG")
    page.locator("#exp-seeds").fill("1")
    page.locator("details[data-section=environment] > summary").click()
    # Bounds are enforced in the form, at the field, as you type ...
    page.locator("#f-n_uavs").fill("100")
    expect(page.locator("#e-n_uavs")).to_have_text("must be at most 64")
    page.locator("#f-n_uavs").fill("")
    expect(page.locator("#e-n_uavs")).to_have_text("")
    for name, value in {**TINY, "episodes": EPISODES}.items():
        page.locator(f"#f-{name}").fill(str(value))
    # ... and again by the server, whose message lands at the field (a rule between fields).
    page.locator("#f-target_max_speed").fill("0.5")
    page.get_by_role("button", name="Launch comparison").click()
    expect(page.locator("#e-target_max_speed")).to_contain_text("uav_max_speed")
    expect(page.locator("#f-target_max_speed")).to_have_attribute("aria-invalid", "true")
    page.screenshot(path=artifacts / "02-launch-server-error.png", full_page=True)
    page.locator("#f-target_max_speed").fill("")
    page.get_by_role("button", name="Launch comparison").click()

    # One experiment of two runs, and its comparison page.
    page.wait_for_url("**/experiments/*")
    experiment_id = int(page.url.rstrip("/").split("/")[-1])
    experiment = httpx.get(f"{server}/api/experiments/{experiment_id}", headers=ADMIN).json()
    assert sorted(r["algo"] for r in experiment["runs"]) == ["cmd-maddpg", "maddpg"]
    assert all(r["config"]["episodes"] == EPISODES for r in experiment["runs"])
    first = min(experiment["runs"], key=lambda r: r["id"])

    # The run page: live points arrive over the socket, the UAVs move.
    page.locator(f"a.run-chip[data-run='{first['id']}']").click()
    page.wait_for_url(f"**/runs/{first['id']}")
    expect(page.locator(".conn")).to_have_text("live")
    info = page.locator("#points-info")
    page.wait_for_function(
        "() => Number(document.querySelector('#points-info').dataset.points) > 0", timeout=90_000
    )
    seen = int(info.get_attribute("data-points") or 0)
    page.wait_for_function(
        f"() => Number(document.querySelector('#points-info').dataset.points) > {seen}",
        timeout=60_000,
    )  # grew without a reload: live points
    page.wait_for_function(
        "() => document.querySelector('.player')?.dataset.episode", timeout=60_000
    )
    before = canvas_pixels(page)
    frame = page.locator(".player").get_attribute("data-frame")
    page.wait_for_function(
        f"() => document.querySelector('.player').dataset.frame !== '{frame}'", timeout=10_000
    )
    assert canvas_pixels(page) != before, "the battlefield did not change while playing"
    page.screenshot(path=artifacts / "03-run-live.png", full_page=True)

    # Keyboard: the canvas pauses on space and steps with the arrows.
    page.locator("canvas.field").focus()
    page.keyboard.press(" ")
    expect(page.locator("button.play")).to_have_attribute("aria-pressed", "false")
    frame = page.locator(".player").get_attribute("data-frame")
    page.keyboard.press("ArrowRight")
    assert page.locator(".player").get_attribute("data-frame") != frame

    # Both runs finish; the comparison shows both groups, the table, and exports.
    runs = wait_runs(server, [r["id"] for r in experiment["runs"]], {"succeeded", "failed"}, 240)
    assert all(r["status"] == "succeeded" for r in runs), [r["reason"] for r in runs]
    page.get_by_role("link", name=f"experiment #{experiment_id} →").click()
    page.wait_for_url(f"**/experiments/{experiment_id}")
    expect(page.locator(".legend li")).to_have_count(2)
    expect(page.locator(".compare-page .legend")).to_contain_text("maddpg")
    expect(page.locator(".compare-page .legend")).to_contain_text("cmd-maddpg")
    rows = page.locator(".metrics-table:not(.per-run) tbody tr")
    expect(rows).to_have_count(len(TABLE_METRICS))
    assert [row.get_attribute("data-metric") for row in rows.all()] == list(TABLE_METRICS)
    # Every metric reaches the table from the worker's episodes, both groups a figure.
    figure = re.compile(r"^-?\d[\d.]*(e[-+]?\d+)? \(1\)")  # one seed per group
    for metric in TABLE_METRICS:
        cells = page.locator(f".metrics-table:not(.per-run) tr[data-metric='{metric}'] td.num")
        expect(cells).to_have_text([figure, figure])
    page.wait_for_function(
        "() => Number(document.querySelector('.compare-chart')?.dataset.points) >= 100"
    )
    page.locator("#cmp-band").select_option("ci95")
    page.locator("#cmp-axis").select_option("env_steps")
    page.wait_for_function("() => location.search.includes('x=env_steps')")
    with page.expect_download() as csv_download:
        page.locator("#export-csv").click()
    csv_text = Path(csv_download.value.path()).read_text()
    assert csv_text.splitlines()[0].startswith("environment steps,maddpg mean,maddpg low")
    assert len(csv_text.splitlines()) > EPISODES // 2  # two envs end episodes at the same step
    with page.expect_download() as png_download:
        page.locator("#export-png").click()
    assert Path(png_download.value.path()).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page.screenshot(path=artifacts / "04-compare.png", full_page=True)

    # Share: create a link, copy it.
    page.locator("#share-panel > summary").click()
    page.locator("#share-create").click()
    share_url = page.locator("input.share-url").first.input_value()
    assert f"{server}/s/" in share_url
    page.locator("button.share-copy").first.click()
    assert page.evaluate("navigator.clipboard.readText()") == share_url
    page.screenshot(path=artifacts / "05-share-created.png")
    share_token = share_url.rsplit("/s/", 1)[1]

    # A fresh browser context opens it: the data, and no write controls.
    guest = new_context(browser)
    shared = guest.new_page()
    guest_errors = console_errors(shared)
    shared.goto(share_url)
    expect(shared.get_by_role("heading", name="e2e MADDPG vs CMD-MADDPG")).to_be_visible()
    expect(shared.locator(".badge.readonly")).to_be_visible()
    shared.wait_for_function(
        "() => Number(document.querySelector('.compare-chart')?.dataset.points) >= 100"
    )
    expect(shared.locator(".metrics-table:not(.per-run) tbody tr")).to_have_count(
        len(TABLE_METRICS)
    )
    assert shared.evaluate("localStorage.getItem('swarmdeck.token')") is None
    for absent in ("#share-panel", "#share-create", "a[href$='/launch']", "[data-action]"):
        expect(shared.locator(absent)).to_have_count(0)
    expect(shared.get_by_role("link", name="Launch")).to_have_count(0)
    shared.screenshot(path=artifacts / "06-shared-compare.png", full_page=True)
    shared.locator(f"a.run-chip[data-run='{first['id']}']").click()
    shared.wait_for_url(f"**/s/{share_token}/runs/{first['id']}")
    expect(shared.locator("#points-info")).to_contain_text("points")
    for absent in ("[data-action=cancel]", "[data-action=retry]", "[data-action=delete]"):
        expect(shared.locator(absent)).to_have_count(0)
    shared.screenshot(path=artifacts / "07-shared-run.png", full_page=True)

    # The server refuses writes with the link's token, whatever the page shows.
    refused = shared.evaluate(
        """async ([token, runId, experimentId]) => {
            const post = (path, body) => fetch(path, {method: "POST", headers: {
                Authorization: `Bearer ${token}`, "Content-Type": "application/json"},
                body: JSON.stringify(body)}).then(r => r.status);
            return [
                await post(`/api/runs/${runId}/cancel`, {}),
                await post(`/api/runs/${runId}/retry`, {}),
                await post("/api/runs", {algo: "maddpg"}),
                await post(`/api/experiments/${experimentId}/share`, {}),
                await fetch(`/api/runs/${runId}`, {method: "DELETE",
                    headers: {Authorization: `Bearer ${token}`}}).then(r => r.status),
            ];
        }""",
        [share_token, first["id"], experiment_id],
    )
    assert refused == [403, 403, 403, 403, 403]

    # Another browser of the same user lists the link without its URL (the server keeps
    # only its hash) and revokes it; that ends the guest's access.
    elsewhere = new_context(browser)
    other = elsewhere.new_page()
    other.goto(f"{server}/experiments/{experiment_id}#token={ADMIN_TOKEN}")
    listed = other.locator("#share-panel li .share-elsewhere")
    expect(listed).to_have_count(1)
    expect(other.locator("#share-panel")).to_have_attribute("open", "")
    expect(other.locator("input.share-url")).to_have_count(0)
    other.locator("button.share-revoke").first.click()
    other.get_by_role("button", name="Revoke link").click()
    expect(listed).to_have_count(0)
    expect(other.locator(".share-inactive")).to_have_text("1 revoked or expired link not shown.")
    elsewhere.close()
    page.reload()  # the browser that made it forgets its URL
    expect(page.locator(".share-inactive")).to_have_text("1 revoked or expired link not shown.")
    expect(page.locator("input.share-url")).to_have_count(0)
    assert page.evaluate(f"localStorage.getItem('swarmdeck.shares.{experiment_id}')") == "[]"
    shared.goto(share_url)
    expect(shared.get_by_role("heading", name="This share link does not work")).to_be_visible()
    shared.screenshot(path=artifacts / "08-shared-revoked.png")

    # The only failed requests: the launch the server refused (422), the revoked link's (401).
    expected = ("status of 422", "status of 401")
    assert not [e for e in errors if not e.endswith(expected) and "422" not in e], errors
    # The guest's: the writes refused above (403), the revoked link's page (404, the page
    # that says so) and its API calls (401).
    guest_expected = (
        "status of 403 (Forbidden)",
        "status of 404 (Not Found)",
        "status of 401 (Unauthorized)",
    )
    assert not [e for e in guest_errors if not e.endswith(guest_expected)], guest_errors
    guest.close()

    # The run page in the dark theme, once the run is done (the README's picture comes from here).
    page.goto(f"{server}/runs/{runs[1]['id']}")
    page.locator("#theme").click()  # auto -> light
    page.locator("#theme").click()  # light -> dark
    assert page.evaluate("document.documentElement.dataset.theme") == "dark"
    page.wait_for_function("() => document.querySelector('.player')?.dataset.episode")
    page.screenshot(path=artifacts / "09-run-dark.png", full_page=True)
    page.locator("#theme").click()  # dark -> auto
    admin.close()


def test_runs_list_cancel_and_retry_with_confirmation(
    server: str, browser: Browser, artifacts: Path
) -> None:
    body = {"algo": "maddpg", "config": {**TINY, "episodes": 100_000}}
    run = httpx.post(f"{server}/api/runs", json=body, headers=ADMIN).json()
    context = new_context(browser)
    page = context.new_page()
    page.goto(f"{server}/#token={ADMIN_TOKEN}")
    row = page.locator(f"tr[data-id='{run['id']}']")
    expect(row).to_be_visible()

    row.get_by_role("button", name="Cancel").click()
    dialog = page.locator("dialog.confirm")
    expect(dialog).to_contain_text(f"Cancel run #{run['id']}")
    page.keyboard.press("Escape")  # says no
    expect(dialog).to_have_count(0)
    assert httpx.get(f"{server}/api/runs/{run['id']}", headers=ADMIN).json()["status"] in {
        "queued",
        "running",
    }
    row.get_by_role("button", name="Cancel").click()
    page.get_by_role("button", name="Cancel run").click()
    expect(row.locator(".status")).to_contain_text("cancelled")
    row.get_by_role("button", name="Retry").click()
    page.get_by_role("button", name="Retry run").click()
    expect(row.locator(".status")).to_contain_text(re.compile("queued|running"))
    page.screenshot(path=artifacts / "10-runs-list.png")

    # Filters live in the URL; selecting runs leads to their comparison.
    page.locator("label:has-text('Status') select").select_option("cancelled")
    page.wait_for_function("() => location.search.includes('status=cancelled')")
    page.locator("label:has-text('Status') select").select_option("")
    row.locator("input[type=checkbox]").check()
    page.get_by_role("button", name="Compare selected (1)").click()
    page.wait_for_url(f"**/compare?runs={run['id']}")
    httpx.post(f"{server}/api/runs/{run['id']}/cancel", headers=ADMIN)
    context.close()


CONTROLS = "main button, main a[href], main input, main select, header button, header a[href]"


# Run 1 and experiment 1 are the first test's (the pages still load without them).
@pytest.mark.parametrize("path", ["/", "/launch", "/experiments", "/runs/1", "/experiments/1"])
def test_every_control_is_reachable_by_keyboard(server: str, browser: Browser, path: str) -> None:
    """Tab reaches every button, link and input of the page (a radio group as one stop, its
    options by arrow keys), each with a name."""
    context = new_context(browser)
    page = context.new_page()
    page.goto(f"{server}{path}#token={ADMIN_TOKEN}")
    page.wait_for_load_state("networkidle")
    page.wait_for_timeout(300)
    reached: set[str] = set()
    for _ in range(400):
        page.keyboard.press("Tab")
        key = page.evaluate(
            """() => { const e = document.activeElement;
            if (!e || e === document.body) return "";
            if (!e.dataset.kbd) e.dataset.kbd = Math.random().toString(36).slice(2);
            return e.dataset.kbd; }"""
        )
        if key in reached:
            break
        if key:
            reached.add(key)
    missing = page.evaluate(
        """() => [...document.querySelectorAll(CONTROLS)].filter(e => !e.disabled &&
        e.offsetParent !== null && !e.closest("details:not([open]) > :not(summary)") &&
        !e.dataset.kbd && !(e.type === "radio" && [...document.getElementsByName(e.name)]
        .some(r => r.dataset.kbd))).map(e => e.outerHTML.slice(0, 80))""".replace(
            "CONTROLS", repr(CONTROLS)
        )
    )
    assert not missing, missing
    unnamed = page.evaluate(
        """() => [...document.querySelectorAll("main button, main input, main select")].filter(e =>
        !(e.getAttribute("aria-label") || e.labels?.length || e.textContent.trim() ||
        e.closest("label"))).map(e => e.outerHTML.slice(0, 80))"""
    )
    assert not unnamed, unnamed
    context.close()


def test_shared_view_has_no_launch_page(server: str, browser: Browser) -> None:
    body = {
        "name": "shared-only",
        "algos": ["maddpg"],
        "seeds": [0],
        "config": {**TINY, "episodes": 2},
    }
    experiment = httpx.post(f"{server}/api/experiments", json=body, headers=ADMIN).json()
    link = httpx.post(
        f"{server}/api/experiments/{experiment['id']}/share", headers=ADMIN, json={}
    ).json()
    context = new_context(browser)
    page = context.new_page()
    page.goto(f"{link['url']}/launch")
    expect(page.get_by_role("heading", name="Not found")).to_be_visible()
    page.goto(f"{link['url']}/runs")
    expect(page.locator("table.runs tbody tr")).to_have_count(1)
    assert json.loads(page.evaluate("JSON.stringify(localStorage)")) == {}
    context.close()

"""The operator's page from `clickbait-ground demo` (a ground station and an
edge in one process on the built-in person-finder scenario) in headless
Chromium: the video plays with each overlay on its own frame, a click on the
target (where the scenario's ground truth puts it on the frame shown) is
acknowledged, tracked and trained on, a negative click and an undo work, the
click -> box latency and the video's fps are measured, and bad input changes
nothing.

The tests share one demo and one page, in file order.
"""

import statistics
import time

import pytest

from conftest import (
    PLAYING,
    PAGE_MS,
    STARTUP_S,
    Process,
    api,
    click_frame_point,
    click_target,
    render_scenario,
    report,
    screenshot,
    view,
    wait_for,
    wait_until,
)

SCENARIO = "person-finder"


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The demo's page URL and its scenario's ground truth (the same render:
    the scenario's train phase with the default seed)."""
    ground = Process("clickbait-ground", "demo", "--scenario", SCENARIO, "--listen", "127.0.0.1:0", log="demo")
    try:
        # Rendered while the demo loads its models.
        truth = render_scenario(tmp_path_factory.mktemp("truth"), SCENARIO)
        yield ground.wait_line("open "), truth
    finally:
        ground.kill()


@pytest.fixture(scope="module")
def page(browser, demo):
    context = browser.new_context(viewport={"width": 1280, "height": 760})
    page = context.new_page()
    page.goto(demo[0])
    wait_for(page, f"c.framesDecoded > 10 && c.shownFrameId !== null && {PLAYING}", STARTUP_S * 1000)
    yield page
    context.close()


def edge_view(page):
    selected = view(page, "selected")
    return next(e for e in view(page, "edges") if e["id"] == selected)


def test_video_plays_with_each_overlay_on_its_frame(page):
    before = view(page, "frameMatch")
    time.sleep(5)
    after = view(page, "frameMatch")
    shown = after["withOverlay"] - before["withOverlay"]
    assert shown >= 5, after
    assert view(page, "overlaysDrawn") > 0
    # Read together: the frame on screen and the overlay drawn over it.
    shown, drawn = page.evaluate("() => [window.clickbait.shownFrameId, window.clickbait.overlayFrameId]")
    assert drawn is None or drawn == shown, (shown, drawn)


def test_a_click_on_the_target_is_tracked_and_trained(page, demo):
    truth = demo[1]
    rounds_before = edge_view(page)["rounds"]
    clicked = click_target(page, truth)
    wait_for(page, "c.lastClick && c.lastClick.drawnAt !== null", 30_000)
    click = view(page, "lastClick")
    assert click["clickId"] is not None and click["box"], click
    assert abs(click["frameId"] - clicked) <= 5, (click, clicked)
    b = click["box"]
    assert b["x"] <= click["x"] <= b["x"] + b["w"] and b["y"] <= click["y"] <= b["y"] + b["h"], click
    wait_for(page, "c.tracker && c.tracker.state === 'tracking'", 30_000)
    wait_until(lambda: edge_view(page)["rounds"] > rounds_before, 120, "rounds counting up")
    # The detector's boxes drawn on the frame they belong to.
    wait_for(page, "c.detectionsDrawn > 0", 120_000)
    screenshot(page, "demo-tracking")


def test_a_negative_click_and_undo(page):
    # A detection on screen: shift-click its centre ("this one is wrong").
    def detection():
        found = view(page, "detections")
        return found[0] if found else None

    d = wait_until(detection, 120, "a detection on screen")
    click_frame_point(page, d["x"] + d["w"] / 2, d["y"] + d["h"] / 2, shift=True)
    wait_until(
        lambda: view(page, "lastNegative") or view(page, "errors"),
        30,
        "the negative click's answer",
    )
    negative = view(page, "lastNegative")
    # The detection may have moved off the point by the time the edge sees
    # the frame: then the edge's refusal is shown, and nothing else changes.
    if negative is None:
        error = view(page, "errors")[-1]
        assert error["code"] == "failed_precondition", error
    else:
        assert negative["clickId"] is not None, negative
    page.keyboard.press("u")
    wait_until(lambda: view(page, "lastUndo"), 30, "the undo's answer")
    undo = view(page, "lastUndo")
    assert undo["undone_click_id"] is not None, undo
    assert page.locator("#message").is_visible()


def test_click_to_box_latency_and_fps_while_training(page, demo):
    truth = demo[1]
    latencies = []
    for _ in range(20):
        count = len(view(page, "clickTimings"))
        click_target(page, truth)
        wait_for(page, f"c.clickTimings.length > {count} && c.clickTimings.at(-1).drawnAt !== null", 30_000)
        last = view(page, "clickTimings")[-1]
        latencies.append(last["drawnAt"] - last["sentAt"])
        time.sleep(0.3)
    # Training runs now: the video's rate over a few seconds of it.
    rounds_before = edge_view(page)["rounds"]
    presented = view(page, "framesPresented")
    match_before = view(page, "frameMatch")
    start = time.monotonic()
    time.sleep(5)
    fps = (view(page, "framesPresented") - presented) / (time.monotonic() - start)
    match = view(page, "frameMatch")
    rounds = edge_view(page)["rounds"] - rounds_before
    with_overlay = match["withOverlay"] - match_before["withOverlay"]
    without = match["withoutOverlay"] - match_before["withoutOverlay"]
    report(
        click_to_box_ms_median=round(statistics.median(latencies), 1),
        click_to_box_ms_max=round(max(latencies), 1),
        clicks=len(latencies),
        page_fps_while_training=round(fps, 1),
        rounds_in_window=rounds,
        frames_with_overlay=with_overlay,
        frames_without_overlay=without,
        latency=view(page, "latency"),
    )
    assert rounds > 0, "training ran during the fps window"
    assert with_overlay > 0, match
    screenshot(page, "demo-after-clicks")


def test_bad_input_gets_a_clear_error_and_changes_nothing(page, browser, demo):
    edge = edge_view(page)
    base = f"/api/edges/{edge['id']}"
    frame_id = view(page, "shownFrameId")
    clicks_before = edge["clicks"]

    status, body = api(page, "POST", f"{base}/click", raw="{not json")
    assert status == 400 and body["code"] == "invalid_argument", body
    status, body = api(page, "POST", f"{base}/click", body={"frame_id": frame_id, "x": "left"})
    assert status == 400 and body["code"] == "invalid_argument", body
    status, body = api(page, "POST", f"{base}/click", body={"frame_id": frame_id, "x": -5.0, "y": 1e6})
    assert status == 400 and body["code"] == "invalid_argument", body
    status, body = api(page, "POST", "/api/edges/e999/click", body={"frame_id": frame_id, "x": 10.0, "y": 10.0})
    assert status == 404 and body["code"] == "not_found", body
    # Garbage on the events socket is ignored.
    page.evaluate(
        """() => new Promise((resolve) => {
            const ws = new WebSocket(`ws://${location.host}/api/events`);
            ws.onopen = () => { ws.send('{"type": "click", "edge": '); ws.send('\\u0000'); ws.close(); resolve(); };
            ws.onerror = () => resolve();
        })"""
    )
    # A click on the letterbox bar beside the frame: the page sends nothing.
    errors = len(view(page, "errors"))
    rect = view(page, "frameRect")
    page.mouse.click(rect["left"] - 5, rect["top"] + 20) if rect["left"] > 5 else page.mouse.click(
        rect["left"] + 20, rect["top"] - 5
    )
    wait_until(lambda: len(view(page, "errors")) > errors, 10, "the page's own error")
    assert "outside the video frame" in view(page, "errors")[-1]["message"]
    assert page.locator("#message").is_visible()

    time.sleep(1.5)  # a fleet update or two
    assert edge_view(page)["clicks"] == clicks_before
    assert view(page, "link") in ("live", "lagging")

    # An unknown edge in the page's address: said so, the fleet's first edge shown instead.
    other = browser.new_page()
    try:
        other.goto(demo[0].rstrip("/") + "/#e999")
        wait_for(other, "c.errors.length > 0 && c.selected !== null", PAGE_MS)
        assert 'no edge "e999"' in view(other, "errors")[0]["message"]
        assert view(other, "selected") == edge["id"]
    finally:
        other.close()


def test_the_pages_rules_itb_and_link_state(page):
    # The page's own modules, loaded as it loads them.
    itb = page.evaluate(
        """async () => (await import('/js/charts.js')).itbs(
            [{ round: 2 }, { round: 5 }, { round: 9 }],
            [[0, 0.10], [2, 0.12], [4, 0.20], [5, 0.21], [8, 0.30]],
        )"""
    )
    # Click 1: AP at 2 -> last before click 2 (round 4); click 2: 5 -> 8; click 3: nothing after it yet.
    assert [round(v, 3) if v is not None else None for v in itb] == [0.08, 0.09, None]
    states = page.evaluate(
        """async () => {
            const { linkState } = await import('/js/link.js');
            const base = { edgeLink: 'live', videoState: 'connected', sinceFrameMs: 40, latencyMs: 80,
                           hadVideo: true, pageFps: 29, edgeFps: 30 };
            return [
                linkState(base),
                linkState({ ...base, sinceFrameMs: 800 }),
                linkState({ ...base, pageFps: 10 }),
                linkState({ ...base, sinceFrameMs: 5000 }),
                linkState({ ...base, edgeLink: 'lost' }),
                linkState({ ...base, videoState: 'failed' }),
                linkState({ ...base, videoState: 'connecting', hadVideo: false }),
            ];
        }"""
    )
    assert states == [
        {"link": "live", "reconnect": False},
        {"link": "lagging", "reconnect": False},
        {"link": "lagging", "reconnect": False},
        {"link": "lost", "reconnect": True},
        {"link": "lost", "reconnect": False},
        {"link": "reconnecting", "reconnect": True},
        {"link": "connecting", "reconnect": False},
    ]

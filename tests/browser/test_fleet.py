"""The fleet through the page: `clickbait-ground serve --edge URL` with
separate `clickbait-edge serve` processes. An edge that restarts while the
page is open shows `lost`, then its video comes back without a reload; with
two edges the page switches between them and pushes a checkpoint from one
to the other, which then reports a new model version.
"""

import re

import pytest

from conftest import (
    PLAYING,
    STARTUP_S,
    click_target,
    render_scenario,
    screenshot,
    start_edge,
    start_ground,
    view,
    wait_for,
    wait_until,
)

# Two edges and a browser share 2 cores: a short folder at a modest rate.
FPS = "15"


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """A short car-chaser folder and its ground truth."""
    folder = tmp_path_factory.mktemp("car-chaser")
    return folder, render_scenario(folder, "car-chaser", frames=60)


@pytest.fixture
def folder(rendered):
    return rendered[0]


def edge_of(page, edge_id):
    return next(e for e in view(page, "edges") if e["id"] == edge_id)


def test_the_page_recovers_when_the_edge_restarts(processes, page, folder):
    edge, url = start_edge(processes, "--source", folder, "--fps", FPS, "--name", "drone-1")
    _, page_url = start_ground(processes, "serve", "--edge", url)
    page.goto(page_url)
    wait_for(page, f"{PLAYING} && c.framesDecoded > 10", STARTUP_S * 1000)
    reload_marker = page.evaluate("() => (window.notReloaded = performance.timeOrigin)")

    edge.kill()
    wait_for(page, "c.link === 'lost'", 30_000)
    assert page.locator("#link").inner_text() == "lost"
    screenshot(page, "edge-lost")

    listen = re.sub(r"^http://", "", url)
    start_edge(processes, "--source", folder, "--fps", FPS, "--name", "drone-1", listen=listen)
    decoded = view(page, "framesPresented")
    wait_for(page, f"{PLAYING} && c.framesPresented > {decoded + 10}", STARTUP_S * 1000)
    assert view(page, "reconnects") >= 1
    assert page.evaluate("() => window.notReloaded") == reload_marker, "the page reloaded"


def test_two_edges_switch_and_push_a_checkpoint(processes, page, rendered):
    folder, truth = rendered
    _, first = start_edge(processes, "--source", folder, "--fps", FPS, "--name", "drone-1")
    _, second = start_edge(processes, "--source", folder, "--fps", FPS, "--name", "drone-2")
    _, page_url = start_ground(processes, "serve", "--edge", first)
    page.goto(page_url)
    wait_for(page, f"{PLAYING} && c.framesDecoded > 10", STARTUP_S * 1000)
    one = view(page, "selected")

    # The second edge, added from the page.
    page.fill("#add-url", second)
    page.click("#add-edge button[type=submit]")
    two = wait_until(
        lambda: next((e["id"] for e in view(page, "edges") if e["url"].rstrip("/") == second and e["link"] == "live"), None),
        STARTUP_S,
        "the added edge live",
    )

    page.click(f"li.edge[data-edge='{two}']")
    wait_for(page, f"c.selected === '{two}' && {PLAYING}", STARTUP_S * 1000)
    presented = view(page, "framesPresented")
    wait_for(page, f"c.framesPresented > {presented + 10}", 60_000)
    page.click(f"li.edge[data-edge='{one}']")
    wait_for(page, f"c.selected === '{one}' && {PLAYING} && c.shownFrameId !== null", STARTUP_S * 1000)

    # Something to push: a click on the first edge's target, and its rounds.
    click_target(page, truth)
    wait_until(lambda: view(page, "lastClick") or view(page, "errors"), 30, "the click's answer")
    assert view(page, "lastClick"), view(page, "errors")
    wait_until(lambda: edge_of(page, one)["model_version"] > 0, 180, "the first edge trained")
    version_before = edge_of(page, two)["model_version"]
    page.select_option("#push-to", two)
    page.click("#push")
    wait_until(lambda: edge_of(page, two)["model_version"] > version_before, 60, "the pushed model on the second edge")
    assert "pushed model" in page.locator("#message").inner_text()
    screenshot(page, "two-edges-pushed")

    # Removing the second edge from the page.
    page.click(f"li.edge[data-edge='{two}'] button.remove")
    wait_until(lambda: all(e["id"] != two for e in view(page, "edges")), 30, "the edge removed")

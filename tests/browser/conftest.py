"""Shared pieces of the browser tests: the built binaries as processes that
announce their address on stdout, headless Chromium through playwright, the
scenario's ground truth, and the page's `window.clickbait` view.

Every wait has a timeout; every process is killed at the end of its test.
"""

import json
import math
import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from playwright.sync_api import sync_playwright

ROOT = Path(__file__).resolve().parents[2]
TARGET = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
# The binaries under test: the dev build, or another (e.g. target/release) for measuring.
BIN = Path(os.environ.get("CLICKBAIT_BIN_DIR", TARGET / "debug"))
ARTEFACTS = TARGET / "browser"
CHROMIUM = os.environ.get("CLICKBAIT_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    # Plain 127.0.0.1 ICE candidates, not mDNS names the edge cannot resolve.
    "--disable-features=WebRtcHideLocalIpsWithMdns",
    "--autoplay-policy=no-user-gesture-required",
]
# Models load and the first frames render on a busy 2-core machine.
STARTUP_S = 180
# The page and its video.
PAGE_MS = 60_000
# The page's link state while its video plays (`lagging` on a busy machine).
PLAYING = "['live', 'lagging'].includes(c.link)"


class Process:
    """A built binary, its stdout read line by line on a thread, its stderr
    in `target/browser/<log>.log`, killed on close."""

    def __init__(self, binary, *args, log):
        self.args = [str(BIN / binary), *map(str, args)]
        ARTEFACTS.mkdir(parents=True, exist_ok=True)
        self.log = ARTEFACTS / f"{log}.log"
        with open(self.log, "w") as stderr:
            self.child = subprocess.Popen(
                self.args, stdout=subprocess.PIPE, stderr=stderr, text=True, bufsize=1
            )
        self.lines = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.child.stdout:
            self.lines.put(line.rstrip("\n"))
        self.lines.put(None)

    def wait_line(self, prefix, timeout=STARTUP_S):
        """The rest of the first stdout line starting with `prefix`."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"{self.args}: no `{prefix}` line in {timeout} s")
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                continue
            if line is None:
                raise RuntimeError(
                    f"{self.args} exited ({self.child.wait()}) before `{prefix}`; see {self.log}"
                )
            if line.startswith(prefix):
                return line[len(prefix):].strip()

    def kill(self):
        if self.child.poll() is None:
            self.child.kill()
        self.child.wait(timeout=30)


@pytest.fixture
def processes(request):
    """Starts processes for one test and kills them all after it."""
    started = []

    def start(binary, *args):
        log = f"{request.node.name}-{binary}-{len(started)}"
        process = Process(binary, *args, log=log)
        started.append(process)
        return process

    yield start
    for process in reversed(started):
        process.kill()


def start_edge(start, *args, listen="127.0.0.1:0"):
    """`clickbait-edge serve`; returns (process, http URL)."""
    edge = start("clickbait-edge", "serve", "--listen", listen, *args)
    return edge, "http://" + edge.wait_line("listening on ")


def start_ground(start, *args):
    """`clickbait-ground serve|demo ...`; returns (process, page URL)."""
    ground = start("clickbait-ground", *args, "--listen", "127.0.0.1:0")
    return ground, ground.wait_line("open ")


@pytest.fixture(scope="session")
def browser():
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        yield chromium
        chromium.close()


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": 1280, "height": 760})
    page = context.new_page()
    page.on("console", lambda m: m.type in ("error", "warning") and print("page:", m.text, file=sys.stderr))
    page.on("pageerror", lambda e: print("page error:", e, file=sys.stderr))
    yield page
    context.close()


def view(page, name):
    """One field of the page's read-only `window.clickbait`."""
    return page.evaluate(f"() => window.clickbait.{name}")


def wait_for(page, condition, timeout_ms=PAGE_MS, arg=None):
    """Waits until the JS `condition` (on `c`, the page's window.clickbait) holds."""
    page.wait_for_function(f"(arg) => {{ const c = window.clickbait; return c && ({condition}); }}", arg=arg, timeout=timeout_ms)


def wait_until(predicate, timeout_s, what):
    """Polls `predicate()` until it is truthy; its value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise TimeoutError(f"{what}: not within {timeout_s} s")


def screenshot(page, name):
    ARTEFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTEFACTS / f"{name}.png"))


def read_truth(folder):
    """A sequence folder's ground truth: per 0-based frame index, (x, y, w, h) or None."""
    boxes = []
    for line in (Path(folder) / "groundtruth.txt").read_text().splitlines():
        values = [float(v) for v in line.replace(",", " ").replace("\t", " ").split()]
        boxes.append(None if any(math.isnan(v) for v in values) or values[2] <= 0 else tuple(values))
    return boxes


def render_scenario(folder, name, frames=None):
    """Renders a built-in scenario's train phase with `clickbait-edge scenario`: its frames and truth."""
    args = [str(BIN / "clickbait-edge"), "scenario", "--name", name, "--phase", "train", "--out", str(folder)]
    if frames:
        args += ["--frames", str(frames)]
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=STARTUP_S)
    return read_truth(folder)


def click_frame_point(page, x, y, shift=False):
    """Clicks the video at frame pixel (x, y), mapped to page pixels the way
    the page maps back; with `shift`, a Shift-click."""
    rect = view(page, "frameRect")
    if shift:
        page.keyboard.down("Shift")
    page.mouse.click(rect["left"] + x * rect["scale"], rect["top"] + y * rect["scale"])
    if shift:
        page.keyboard.up("Shift")


def click_target(page, truth):
    """Clicks the truth box's centre on a frame shown with the target in it;
    returns the frame id the page showed just before."""
    def shown_target():
        frame_id = view(page, "shownFrameId")
        box = truth[frame_id % len(truth)] if frame_id is not None else None
        return (frame_id, box) if box else None

    frame_id, box = wait_until(shown_target, 60, "a frame with the target on screen")
    click_frame_point(page, box[0] + box[2] / 2, box[1] + box[3] / 2)
    return frame_id


def api(page, method, path, body=None, raw=None):
    """Calls the station's API from the page itself; (status, JSON or text)."""
    return page.evaluate(
        """async ([method, path, body, raw]) => {
            const init = { method, headers: { 'content-type': 'application/json' } };
            if (raw !== null) init.body = raw; else if (body !== null) init.body = JSON.stringify(body);
            const r = await fetch(path, init);
            const text = await r.text();
            let json = null; try { json = JSON.parse(text); } catch {}
            return [r.status, json ?? text];
        }""",
        [method, path, body, raw],
    )


def report(**figures):
    """Prints the measured figures as one JSON line (the lead quotes it)."""
    print("BROWSER_FIGURES " + json.dumps(figures), flush=True)

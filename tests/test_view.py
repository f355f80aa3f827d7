"""The live browser view (python -m hot_warp.view): a real server, loaded in headless Chromium (Debian's package, driven
by Playwright; `make headless` installs it), whose WebGL picture (software rendering: SwiftShader) shows the hands,
the bottles and the reference's keypoints."""

import io
import os
import queue
import shutil
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from .envutil import save_hover_dataset

CHROMIUM_FLAGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-gpu-sandbox",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
                  "--disable-dev-shm-usage"]
"""Headless on a machine without a GPU or a network: WebGL through SwiftShader, no calls home."""


def _chromium() -> str | None:
    for name in (os.environ.get("HOT_WARP_CHROMIUM", ""), "chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name) if name else None
        if path:
            return path
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _picture_counts(png: bytes) -> tuple[int, int, int]:
    """(shape pixels, green keypoint pixels, all pixels) of a screenshot where only the 3D canvas is visible: the
    background and the ground grid are near white; the hands and bottles are shaded grey."""
    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int32)
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    shape = (a.max(axis=2) < 190) & (np.ptp(a, axis=2) < 40)
    green = (g > r + 60) & (g > b + 60)
    return int(shape.sum()), int(green.sum()), int(r.size)


@pytest.fixture
def server(tmp_path):
    pytest.importorskip("viser", reason="the view extra is not installed (pip install -e '.[view]')")
    data = str(tmp_path / "data")
    save_hover_dataset(data, "test", frames=40, clips=2)
    port = _free_port()
    env = dict(os.environ, HOT_WARP_QUIET="1")
    proc = subprocess.Popen([sys.executable, "-m", "hot_warp.view", "--open-loop", "--data", data, "--num-envs", "2", "--host", "127.0.0.1",
                             "--port", str(port), "--seconds", "90"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True).start()
    url, log, deadline = None, [], time.monotonic() + 90
    while url is None and time.monotonic() < deadline and proc.poll() is None:
        try:
            line = lines.get(timeout=1.0)
        except queue.Empty:
            continue
        log.append(line)
        if line.startswith("view: http"):
            url = line.split()[1]
    try:
        assert url, "hot_warp.view did not start:\n" + "".join(log[-30:])
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_browser_view_shows_the_worlds(server):
    chromium = _chromium()
    if chromium is None:
        pytest.skip("no Chromium on this machine (make headless installs Debian's chromium; or set HOT_WARP_CHROMIUM)")
    playwright = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (the dev extra)")
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_FLAGS)
        try:
            page = browser.new_page(viewport={"width": 800, "height": 600})
            page.goto(server, wait_until="load")
            page.wait_for_selector("canvas", timeout=30000)
            page.add_style_tag(content="* { visibility: hidden !important; } canvas { visibility: visible !important; }")
            counts, deadline = (0, 0, 1), time.monotonic() + 40
            while time.monotonic() < deadline:
                counts = _picture_counts(page.screenshot())
                if counts[0] > 0.005 * counts[2] and counts[1] > 5:
                    break
                page.wait_for_timeout(500)
        finally:
            browser.close()
    shape, green, total = counts
    assert shape > 0.005 * total, f"the canvas shows no hand or object ({shape} of {total} pixels)"
    assert green > 5, f"the reference's keypoints are not drawn ({green} green pixels)"

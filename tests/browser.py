"""Headless Chromium for the Meshcat page tests: screenshots and colour counts."""

import os
import re
import shutil
import subprocess
import tempfile

import numpy as np
from PIL import Image

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]
SIZE = (800, 560)


def open_page(url: str, out: str, wait_ms: int = 4000, virtual_time: bool = False, timeout: float = 240.0):
    """Open url in headless Chromium; returns (screenshot as an (h, w, 3) int array, the scene-tree names).

    ``virtual_time``: a static page (it finishes loading: stop after 2 wait_ms of real time, or on
    load, with wait_ms of virtual time as the fallback); otherwise stop after wait_ms of real time
    (a live page, whose websocket keeps it loading).  The names are those of the
    Meshcat scene-tree panel in the DOM Chromium rendered.
    """
    assert os.path.exists(CHROMIUM), "headless Chromium is needed (Debian package chromium; .ci/run installs it)"
    # Attempts: this Chromium hangs on a --virtual-time-budget screenshot of the replay page more often
    # than not (idle machine: killed at 120 s, while a real-time budget draws both arms in 2.5 s), so a
    # static page gets a real-time budget first and virtual time only as the fallback of a stalled
    # attempt; a stall of the last attempt fails the test.
    if virtual_time:
        attempts = [(f"--timeout={2 * wait_ms}", timeout), (f"--virtual-time-budget={wait_ms}", 90.0)]
    else:
        attempts = [(f"--timeout={wait_ms}", timeout), (f"--timeout={wait_ms}", timeout)]
    for k, (timing, limit) in enumerate(attempts):
        profile = tempfile.mkdtemp(prefix="chromium-")
        command = [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", f"--screenshot={out}", "--dump-dom",
                   f"--window-size={SIZE[0]},{SIZE[1]}", timing, url]
        try:   # a generous bound: software-rendered WebGL on a loaded 2-core machine is slow, not wrong
            done = subprocess.run(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, timeout=limit,
                                  check=False)
            break
        except subprocess.TimeoutExpired:
            if k == len(attempts) - 1:
                raise
        finally:
            shutil.rmtree(profile, ignore_errors=True)
    assert os.path.exists(out), f"Chromium wrote no screenshot of {url}"
    titles = re.findall(r'<li class="title">([^<]*)<', done.stdout.decode(errors="replace"))
    return np.asarray(Image.open(out).convert("RGB")).astype(int), titles


def blue_pixels(image) -> np.ndarray:
    """Mask of the local arm's blue (and the ghost's, where it is not washed out)."""
    r, b = image[..., 0], image[..., 2]
    return (b > 140) & (b - r > 80)


def orange_pixels(image) -> np.ndarray:
    """Mask of the remote arm's orange (the brown table is darker and less saturated)."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return (r > 170) & (r - b > 110) & (g > 60) & (g < 200)


def counts_by_half(image) -> dict:
    """Blue pixels in the left half (local arm's region) and orange in the right half (remote's)."""
    w = image.shape[1]
    return {"local_blue": int(blue_pixels(image[:, : w // 2]).sum()),
            "remote_orange": int(orange_pixels(image[:, w // 2:]).sum()),
            "orange_left": int(orange_pixels(image[:, : w // 2]).sum())}


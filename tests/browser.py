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



class Page:
    """A headless Chromium page driven over the DevTools protocol (``--remote-debugging-pipe``: JSON
    messages on the inherited fds 3 and 4, no websocket client needed): evaluate JavaScript, send key
    presses, click, take screenshots.  Use as a context manager; it kills Chromium on exit."""

    def __init__(self, url: str, size=SIZE):
        import json
        import threading

        assert os.path.exists(CHROMIUM), "headless Chromium is needed (Debian package chromium)"
        self._json = json
        to_chrome_r, self._to_chrome = os.pipe()
        self._from_chrome, from_chrome_w = os.pipe()
        self._profile = tempfile.mkdtemp(prefix="chromium-")
        command = ["bash", "-c", f'exec "$0" "$@" 3<&{to_chrome_r} 4>&{from_chrome_w}', CHROMIUM, *FLAGS,
                   "--remote-debugging-pipe", f"--user-data-dir={self._profile}",
                   f"--window-size={size[0]},{size[1]}", "about:blank"]
        self.process = subprocess.Popen(command, pass_fds=(to_chrome_r, from_chrome_w),
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._next = 0
        self._replies = {}
        self._cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self._session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        self.call("Page.enable")
        self.call("Page.navigate", url=url)

    def _read(self):
        buffer = b""
        while True:
            try:
                chunk = os.read(self._from_chrome, 1 << 16)
            except OSError:
                chunk = b""
            if not chunk:
                with self._cond:
                    self._replies[None] = "closed"
                    self._cond.notify_all()
                return
            buffer += chunk
            while b"\0" in buffer:
                message, buffer = buffer.split(b"\0", 1)
                doc = self._json.loads(message)
                if "id" in doc:
                    with self._cond:
                        self._replies[doc["id"]] = doc
                        self._cond.notify_all()

    def call(self, method: str, timeout: float = 120.0, **params):
        """One DevTools command; returns its result (AssertionError on a protocol error)."""
        import time

        self._next += 1
        key = self._next
        message = {"id": key, "method": method, "params": params}
        if method not in ("Target.createTarget", "Target.attachToTarget"):
            message["sessionId"] = self._session
        os.write(self._to_chrome, self._json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + timeout
        with self._cond:
            while key not in self._replies:
                assert None not in self._replies, "Chromium closed its DevTools pipe"
                left = deadline - time.monotonic()
                assert left > 0, f"no reply to {method} within {timeout:g} s"
                self._cond.wait(left)
            reply = self._replies.pop(key)
        assert "error" not in reply, reply["error"]
        return reply.get("result", {})

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page."""
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return result.get("result", {}).get("value")

    def wait_for(self, expression: str, timeout: float = 120.0, poll: float = 0.25):
        """Poll a JavaScript expression until it is truthy; returns its value (AssertionError at timeout)."""
        import time

        deadline = time.monotonic() + timeout
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            assert time.monotonic() < deadline, f"still false after {timeout:g} s: {expression}"
            time.sleep(poll)

    def text(self) -> str:
        """The page's visible text (the control panel's labels among it)."""
        return self.evaluate("document.body.innerText") or ""

    def key(self, code: str, key: str, key_code: int, repeat: bool = False) -> None:
        """One key-down and key-up of ``code`` (e.g. "ArrowUp", "ArrowUp", 38); ``repeat``: an
        auto-repeat key-down only (what a held key sends after the first)."""
        self.call("Input.dispatchKeyEvent", type="keyDown", code=code, key=key, windowsVirtualKeyCode=key_code,
                  autoRepeat=repeat)
        if not repeat:
            self.call("Input.dispatchKeyEvent", type="keyUp", code=code, key=key, windowsVirtualKeyCode=key_code)

    def hold(self, code: str, key: str, key_code: int, seconds: float, rate: float = 30.0,
             delay: float = 0.4) -> int:
        """Hold a key like a keyboard does: a key-down, a ``delay`` pause, then repeats at ``rate`` Hz,
        for ``seconds`` of wall time; returns (key-downs sent, s between the first and the last)."""
        import time

        start = time.monotonic()
        self.call("Input.dispatchKeyEvent", type="keyDown", code=code, key=key, windowsVirtualKeyCode=key_code)
        sent, last = 1, start
        time.sleep(min(delay, seconds))
        while time.monotonic() - start < seconds:
            self.call("Input.dispatchKeyEvent", type="keyDown", code=code, key=key, windowsVirtualKeyCode=key_code,
                      autoRepeat=True)
            sent, last = sent + 1, time.monotonic()
            time.sleep(1.0 / rate)
        self.call("Input.dispatchKeyEvent", type="keyUp", code=code, key=key, windowsVirtualKeyCode=key_code)
        return sent, last - start

    def click_text(self, text: str) -> bool:
        """Click the control-panel element whose label is ``text`` (or the panel's "Open Controls");
        whether one was found."""
        import json

        return bool(self.evaluate(
            "(() => { for (const el of document.querySelectorAll('.property-name, .close-button')) {"
            f" if (el.textContent === {json.dumps(text)}) {{"
            " (el.classList.contains('close-button') ? el : el.parentElement).click(); return true; } }"
            " return false; })()"))

    def screenshot(self, out: str):
        """Save a PNG screenshot to ``out``; returns it as an (h, w, 3) int array."""
        import base64

        data = self.call("Page.captureScreenshot", format="png")["data"]
        with open(out, "wb") as f:
            f.write(base64.b64decode(data))
        return np.asarray(Image.open(out).convert("RGB")).astype(int)

    def close(self) -> None:
        """Kill Chromium and remove its profile."""
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()
        for fd in (self._to_chrome, self._from_chrome):
            try:
                os.close(fd)
            except OSError:
                pass
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def green_pixels(image) -> np.ndarray:
    """Mask of the operator's target ghost and the reflected-force arrow (green)."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return (g > 120) & (g - r > 50) & (g - b > 40)

"""Headless Chromium driven over the DevTools protocol on a pipe (stdlib only), for the
report tests (tests/test_reports_browser.py).

    with Browser.start(tmp_dir) as b:
        page = b.load(Path("report.html"))      # console errors, requests, load event
        shot = page.screenshot(390)             # PNG bytes at a 390 px wide viewport
        page.eval("document.title")

Chromium runs with ``--remote-debugging-pipe``: commands are NUL-terminated JSON on its fd 3,
answers and events on its fd 4 (no port, no network). Every wait is bounded.
"""

from __future__ import annotations

import json
import os
import queue
import re
import shutil
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-extensions", "--disable-default-apps", "--mute-audio",
         "--hide-scrollbars", "--disable-dev-shm-usage", "--remote-debugging-pipe"]
LOCAL_SCHEMES = ("file:", "data:", "about:", "blob:", "chrome:", "devtools:")


def chromium() -> str | None:
    """The Chromium executable, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        exe = shutil.which(name)
        if exe:
            return exe
    return None


class CdpError(RuntimeError):
    pass


@dataclass
class Page:
    browser: Browser
    session: str
    url: str
    console_errors: list = field(default_factory=list)
    requests: list = field(default_factory=list)

    def send(self, method: str, params: dict | None = None, timeout: float = 20.0) -> dict:
        return self.browser.send(method, params, self.session, timeout)

    def eval(self, expression: str, timeout: float = 20.0):
        """The value of a JavaScript expression (promises awaited); CdpError on a throw."""
        r = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                           "awaitPromise": True}, timeout)
        if "exceptionDetails" in r:
            raise CdpError(f"{expression!r}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def settle(self) -> None:
        """Two animation frames: layout, resize handlers and pending draws have run."""
        self.eval("new Promise(r => requestAnimationFrame(() => requestAnimationFrame("
                  "() => r(1))))")

    def resize(self, width: int, height: int = 900) -> None:
        self.send("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": height, "deviceScaleFactor": 1,
                   "mobile": width < 600})
        self.eval("window.dispatchEvent(new Event('resize')); 1")
        self.settle()

    def screenshot(self, width: int, height: int = 900) -> bytes:
        import base64

        self.resize(width, height)
        r = self.send("Page.captureScreenshot", {"format": "png"})
        return base64.b64decode(r["data"])

    def dom(self) -> str:
        """The DOM as the page's scripts left it (what --dump-dom prints)."""
        return self.eval("document.documentElement.outerHTML")

    def collect(self) -> None:
        """File the events that arrived so far (console errors, requests) on this page."""
        for ev in self.browser.drain(self.session):
            self.handle(ev)

    def handle(self, ev: dict) -> None:
        """File one event of this page's session."""
        m, p = ev["method"], ev.get("params", {})
        if m == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            self.console_errors.append(
                f"exception: {d.get('exception', {}).get('description') or d.get('text')}")
        elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            self.console_errors.append("console.error: " + " ".join(
                str(a.get("value", a.get("description", ""))) for a in p.get("args", [])))
        elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            e = p["entry"]
            self.console_errors.append(f"log ({e.get('source')}): {e.get('text')} "
                                       f"{e.get('url', '')}")
        elif m == "Network.requestWillBeSent":
            self.requests.append(p.get("request", {}).get("url", ""))

    @property
    def external_requests(self) -> list[str]:
        return [u for u in self.requests if not u.startswith(LOCAL_SCHEMES)]


class Browser:
    def __init__(self, proc: subprocess.Popen, rfd: int, wfd: int):
        self.proc, self.rfd, self.wfd = proc, rfd, wfd
        self.next_id = 0
        self.replies: dict[int, dict] = {}
        self.events: queue.Queue = queue.Queue()
        self.lock = threading.Condition()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    @classmethod
    def start(cls, tmp: Path, exe: str | None = None) -> Browser:
        exe = exe or chromium()
        if exe is None:
            raise CdpError("no chromium executable")
        to_chrome_r, to_chrome_w = os.pipe()
        from_chrome_r, from_chrome_w = os.pipe()
        profile = Path(tmp) / "chromium-profile"
        profile.mkdir(parents=True, exist_ok=True)
        args = [exe, *FLAGS, f"--user-data-dir={profile}", "about:blank"]
        # the protocol's fds 3 (commands in) and 4 (answers out), set up by bash (dash takes
        # single-digit fds only)
        bash = shutil.which("bash") or "/bin/bash"
        proc = subprocess.Popen(
            [bash, "-c", f'exec "$@" 3<&{to_chrome_r} 4>&{from_chrome_w}', "bash", *args],
            pass_fds=(to_chrome_r, from_chrome_w), stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=open(profile / "stderr.log", "wb"),
            env={**os.environ, "HOME": str(profile)})
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        b = cls(proc, from_chrome_r, to_chrome_w)
        try:
            b.send("Browser.getVersion", timeout=30.0)
        except (CdpError, OSError) as e:
            b.close()
            log = (profile / "stderr.log").read_text(errors="replace")[-2000:]
            raise CdpError(f"chromium did not start ({e}): {log}") from None
        return b

    def _read(self) -> None:
        buf = b""
        while True:
            try:
                chunk = os.read(self.rfd, 1 << 16)
            except OSError:
                chunk = b""
            if not chunk:
                with self.lock:
                    self.replies[-1] = {"error": {"message": "chromium closed the pipe"}}
                    self.lock.notify_all()
                return
            buf += chunk
            while b"\0" in buf:
                msg, buf = buf.split(b"\0", 1)
                doc = json.loads(msg)
                if "id" in doc:
                    with self.lock:
                        self.replies[doc["id"]] = doc
                        self.lock.notify_all()
                else:
                    self.events.put(doc)

    def send(self, method: str, params: dict | None = None, session: str | None = None,
             timeout: float = 20.0) -> dict:
        self.next_id += 1
        i = self.next_id
        msg: dict = {"id": i, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.wfd, json.dumps(msg).encode() + b"\0")
        end = time.monotonic() + timeout
        with self.lock:
            while i not in self.replies and -1 not in self.replies:
                left = end - time.monotonic()
                if left <= 0:
                    raise CdpError(f"{method}: no answer in {timeout} s")
                self.lock.wait(left)
            doc = self.replies.pop(i, None) or self.replies[-1]
        if "error" in doc:
            raise CdpError(f"{method}: {doc['error'].get('message')}")
        return doc.get("result", {})

    def drain(self, session: str) -> list[dict]:
        out, keep = [], []
        while True:
            try:
                ev = self.events.get_nowait()
            except queue.Empty:
                break
            (out if ev.get("sessionId") == session else keep).append(ev)
        for ev in keep:
            self.events.put(ev)
        return out

    def wait_event(self, session: str, method: str, page: Page, timeout: float = 20.0) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                ev = self.events.get(timeout=max(0.01, min(0.2, end - time.monotonic())))
            except queue.Empty:
                continue
            if ev.get("sessionId") != session:
                continue
            page.handle(ev)
            if ev["method"] == method:
                return
        raise CdpError(f"no {method} in {timeout} s")

    def load(self, path: Path, width: int = 1280, height: int = 900) -> Page:
        """Open ``path`` in a new tab with console and network events on; after its load
        event, with the console errors and requests seen so far collected."""
        tid = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        sid = self.send("Target.attachToTarget", {"targetId": tid, "flatten": True})[
            "sessionId"]
        page = Page(self, sid, Path(path).resolve().as_uri())
        for m in ("Page.enable", "Runtime.enable", "Log.enable", "Network.enable"):
            page.send(m)
        page.send("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
        page.send("Page.navigate", {"url": page.url})
        self.wait_event(sid, "Page.loadEventFired", page)
        page.settle()
        page.collect()
        return page

    def close(self) -> None:
        try:
            self.send("Browser.close", timeout=5.0)
        except (CdpError, OSError):  # OSError: chromium is gone already (broken pipe)
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)
        for fd in (self.wfd, self.rfd):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def image_stats(png: bytes) -> dict:
    """Width, height, distinct colours and the share of pixels that are not background."""
    import io

    import numpy as np
    from PIL import Image

    im = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    flat = im.reshape(-1, 3)
    bg = flat[0]
    return {"width": im.shape[1], "height": im.shape[0],
            "colours": int(len(np.unique(flat[:: max(1, len(flat) // 200000)], axis=0))),
            "ink": float(np.mean(np.any(flat != bg, axis=1)))}


# ------------------------------------------------------------------------------ report checks

URL = re.compile(r"https?://", re.I)
WIDTHS = (390, 1280)  # a phone, a laptop


def self_contained(path: Path) -> str:
    """The page's text, after asserting it needs nothing outside itself: no http(s) URL, no
    external script, style sheet, frame or image, a viewport for phones."""
    text = Path(path).read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    assert not URL.search(text), URL.search(text)
    assert not re.search(r"<(link|iframe|object|embed)\b", text, re.I)
    assert not re.search(r"<script[^>]*\bsrc=", text, re.I)
    for m in re.finditer(r"\b(?:src|href)\s*=\s*\"([^\"]*)\"", text):
        assert m.group(1).startswith(("data:", "#")), m.group(1)[:80]
    assert "url(" not in text and "@import" not in text
    assert 'name="viewport"' in text
    return text


def check_page(browser: Browser, html: Path, name: str, tmp: Path) -> Page:
    """Load a report; assert screenshots at :data:`WIDTHS` that are not blank and do not
    scroll sideways, no console error, no request leaving the file. ``MCL_REPORT_SHOTS=DIR``
    keeps the screenshots there."""
    page = browser.load(html)
    keep = os.environ.get("MCL_REPORT_SHOTS")
    for w in WIDTHS:
        png = page.screenshot(w)
        st = image_stats(png)
        assert st["width"] == w
        assert st["ink"] > 0.05 and st["colours"] > 16, (name, w, st)  # not a blank page
        sw = page.eval("document.documentElement.scrollWidth")
        assert sw <= w + 1, f"{name}: the page scrolls sideways at {w} px ({sw} px wide)"
        (Path(tmp) / f"{name}_{w}.png").write_bytes(png)
        if keep:
            Path(keep).mkdir(parents=True, exist_ok=True)
            (Path(keep) / f"{name}_{w}.png").write_bytes(png)
    page.collect()
    assert page.console_errors == [], page.console_errors
    assert page.external_requests == [], page.external_requests
    return page


def browser_or_skip(tmp: Path):
    """A started Browser, or pytest.skip with the reason."""
    import pytest

    exe = chromium()
    if exe is None:
        pytest.skip("Chromium not found (Debian: apt-get install chromium; .ci/run does): "
                    "the reports are not checked in a browser")
    return Browser.start(tmp, exe)

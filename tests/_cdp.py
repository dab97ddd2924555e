"""A minimal Chrome DevTools protocol client for the browser tests: headless Chromium with
``--remote-debugging-pipe`` (commands on its fd 3, replies on fd 4, NUL-terminated JSON), so it needs no
websocket library and nothing downloaded at test time. One page per :class:`Browser`; it records the page's
events (exceptions, console errors, log entries, network requests) for the checks."""

from __future__ import annotations

import base64
import json
import os
import select
import shutil
import subprocess
import tempfile
import time

CHROMIUM = "/usr/bin/chromium"  # Debian's chromium package (.ci/run installs it when missing)
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--disable-extensions", "--disable-dev-shm-usage", "--hide-scrollbars", "--mute-audio",
         "--remote-debugging-pipe"]
"""Software WebGL (SwiftShader: plotly's 3D scene needs WebGL, and there is no GPU), no network of its own."""


class Browser:
    """Headless Chromium driven over the DevTools pipe; ``width`` × ``height`` CSS pixels at scale 1."""

    def __init__(self, executable: str = CHROMIUM, width: int = 1400, height: int = 900):
        self.profile = tempfile.mkdtemp(prefix="ipp-chromium-")  # a new empty profile every time
        commands_in, self._commands = os.pipe()
        self._replies, replies_out = os.pipe()

        def child():  # the browser reads fd 3 and writes fd 4; dup first so dup2 never targets its own source
            a, b = os.dup(commands_in), os.dup(replies_out)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen([executable, *FLAGS, f"--user-data-dir={self.profile}", "about:blank"],
                                     preexec_fn=child, close_fds=False, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(commands_in)
        os.close(replies_out)
        self._buffer, self._id, self.events = b"", 0, []
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.call(f"{domain}.enable", page=True)
        self.call("Emulation.setDeviceMetricsOverride", page=True, width=width, height=height, deviceScaleFactor=1,
                  mobile=False)

    def _message(self, timeout: float) -> dict:
        end = time.time() + timeout
        while b"\0" not in self._buffer:
            left = end - time.time()
            if left <= 0 or not select.select([self._replies], [], [], left)[0]:
                raise TimeoutError(f"chromium sent nothing for {timeout} s")
            chunk = os.read(self._replies, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed the DevTools pipe (it exited)")
            self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def call(self, method: str, page: bool = False, timeout: float = 60, **params) -> dict:
        """Send a DevTools command (to the page's session if ``page``) and return its result; events that
        arrive meanwhile are kept in :attr:`events`."""
        self._id += 1
        message = {"id": self._id, "method": method, "params": params}
        if page:
            message["sessionId"] = self.session
        os.write(self._commands, json.dumps(message).encode() + b"\0")
        while True:
            reply = self._message(timeout)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page (promises awaited)."""
        result = self.call("Runtime.evaluate", page=True, expression=expression, returnByValue=True,
                           awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails'].get('text')}")
        return result["result"].get("value")

    def open(self, url: str, ready: str = "true", timeout: float = 90) -> None:
        """Navigate to ``url`` and wait until the document has loaded and ``ready`` (JavaScript) is truthy."""
        self.call("Page.navigate", page=True, url=url)
        end = time.time() + timeout
        while time.time() < end:
            try:
                if self.evaluate(f"document.readyState === 'complete' && !!({ready})"):
                    return
            except RuntimeError:
                pass  # the page is still being replaced
            time.sleep(0.2)
        raise TimeoutError(f"{url}: not ready ({ready}) after {timeout} s")

    def screenshot(self, path) -> None:
        data = self.call("Page.captureScreenshot", page=True, format="png")["data"]
        with open(path, "wb") as handle:
            handle.write(base64.b64decode(data))

    def errors(self) -> list[str]:
        """JavaScript exceptions, console errors and error log entries seen so far."""
        found = []
        for event in self.events:
            method, params = event.get("method"), event.get("params", {})
            if method == "Runtime.exceptionThrown":
                details = params["exceptionDetails"]
                found.append(f"exception: {details.get('text')} {details.get('exception', {}).get('description', '')}")
            elif method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
                values = [a.get("value", a.get("description")) for a in params["args"]]
                found.append(f"console.{params['type']}: {values}")
            elif method == "Log.entryAdded" and params["entry"].get("level") == "error":
                found.append(f"log: {params['entry'].get('text')} {params['entry'].get('url', '')}")
        return found

    def requests(self) -> list[str]:
        """URLs the page requested."""
        return [e["params"]["request"]["url"] for e in self.events if e.get("method") == "Network.requestWillBeSent"]

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout=10)
        except (RuntimeError, TimeoutError, OSError):
            pass
        try:
            self.proc.wait(15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._commands)
        os.close(self._replies)
        shutil.rmtree(self.profile, ignore_errors=True)

"""Headless Chromium driven over the DevTools protocol on a pipe (--remote-debugging-pipe):
commands go in on fd 3, replies come out on fd 4, NUL-separated JSON. No websocket library and
no debugging port to bind. Settings from REFERENCE.md section 5 (software WebGL for the viewer)."""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-extensions",
)


def chromium_path() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


class Browser:
    """One headless Chromium with one page; `close()` ends it by its PID."""

    def __init__(
        self, *, binary: str, width: int = 1280, height: int = 800, log: Path | None = None
    ) -> None:
        to_chrome_r, to_chrome_w = os.pipe()
        from_chrome_r, from_chrome_w = os.pipe()
        self.profile = tempfile.mkdtemp(prefix="autolabel-chromium-")

        def child_fds() -> None:
            os.dup2(to_chrome_r, 3)
            os.dup2(from_chrome_w, 4)

        err = open(log, "wb") if log is not None else subprocess.DEVNULL  # noqa: SIM115
        self.proc = subprocess.Popen(
            [binary, *FLAGS, "--remote-debugging-pipe", f"--user-data-dir={self.profile}",
             f"--window-size={width},{height}", "about:blank"],
            pass_fds=(3, 4),  # kept open in the child after child_fds put the pipes there
            preexec_fn=child_fds,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=err,
        )  # fmt: skip
        if log is not None:
            err.close()  # type: ignore[union-attr]
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._w = os.fdopen(to_chrome_w, "wb", buffering=0)
        self._r = os.fdopen(from_chrome_r, "rb", buffering=0)
        self._buf = b""
        self._next_id = 0
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)[
            "sessionId"
        ]
        self.call("Page.enable", session=self.session)

    def call(self, method: str, *, session: str | None = None, **params: Any) -> dict[str, Any]:
        self._next_id += 1
        msg: dict[str, Any] = {"id": self._next_id, "method": method, "params": params}
        if session is not None:
            msg["sessionId"] = session
        self._w.write(json.dumps(msg).encode() + b"\0")
        while True:
            while b"\0" not in self._buf:
                chunk = self._r.read(1 << 16)
                if not chunk:
                    raise RuntimeError(f"chromium closed the DevTools pipe during {method}")
                self._buf += chunk
            raw, self._buf = self._buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._next_id:  # events (no id) are skipped
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    def navigate(self, url: str) -> None:
        self.call("Page.navigate", session=self.session, url=url)

    def screenshot_png(self) -> bytes:
        data = self.call("Page.captureScreenshot", session=self.session, format="png")["data"]
        return base64.b64decode(data)

    def location(self) -> str:
        return str(self.evaluate("location.href"))

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (JSON-serialisable results)."""
        res = self.call(
            "Runtime.evaluate", session=self.session, expression=expression, returnByValue=True
        )
        if "exceptionDetails" in res:
            raise RuntimeError(f"{expression!r} threw: {res['exceptionDetails']}")
        return res["result"].get("value")

    def press(self, key: str) -> None:
        """One key typed into the focused element: a printable character or "Enter"."""
        if key == "Enter":
            down: dict[str, Any] = {
                "key": "Enter",
                "code": "Enter",
                "text": "\r",
                "windowsVirtualKeyCode": 13,
            }
        elif len(key) == 1:
            down = {"key": key, "text": key}
            if key.isascii() and key.isalpha():
                down |= {"code": f"Key{key.upper()}", "windowsVirtualKeyCode": ord(key.upper())}
            elif key.isdigit():
                down |= {"code": f"Digit{key}", "windowsVirtualKeyCode": ord(key)}
        else:
            raise ValueError(f"press() takes one character or 'Enter', got {key!r}")
        self.call("Input.dispatchKeyEvent", session=self.session, type="keyDown", **down)
        up = {k: v for k, v in down.items() if k != "text"}
        self.call("Input.dispatchKeyEvent", session=self.session, type="keyUp", **up)

    def type_text(self, text: str) -> None:
        """Text typed into the focused element, character by character."""
        for ch in text:
            self.press(ch)

    def close(self) -> None:
        for f in (self._w, self._r):
            f.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)

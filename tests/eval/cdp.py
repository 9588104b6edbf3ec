"""A minimal Chrome DevTools Protocol client over ``--remote-debugging-pipe``.

Chromium reads NUL-terminated JSON commands on file descriptor 3 and writes replies and events
on descriptor 4, so the tests drive a real browser with the standard library alone: no
WebSocket package, no driver binary, no port to pick. ``posix_spawn`` places the pipe ends on
3 and 4 (a shell cannot: dash takes single-digit descriptors only).
"""

from __future__ import annotations

import fcntl
import json
import os
import select
import signal
import time


class CdpError(RuntimeError):
    pass


def _move_high(fd: int) -> int:
    high = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10)
    os.close(fd)
    return high


class Browser:
    """A headless Chromium with one page attached (``flatten`` sessions)."""

    def __init__(self, executable: str, user_data_dir: str, width: int = 1200,
                 height: int = 1600):
        to_chrome_r, self._to_chrome = os.pipe()
        self._from_chrome, from_chrome_w = os.pipe()
        # The child's ends move above 9 first, so that the dup2 onto 3 and 4 below can never
        # overwrite one another (a pipe end may itself be fd 3 or 4).
        to_chrome_r, from_chrome_w = (_move_high(fd) for fd in (to_chrome_r, from_chrome_w))
        args = [executable, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--remote-debugging-pipe", f"--user-data-dir={user_data_dir}",
                f"--window-size={width},{height}", "about:blank"]
        null = [(os.POSIX_SPAWN_OPEN, fd, os.devnull, flags, 0)
                for fd, flags in ((0, os.O_RDONLY), (1, os.O_WRONLY), (2, os.O_WRONLY))]
        self.pid = os.posix_spawn(executable, args, os.environ, file_actions=null + [
            (os.POSIX_SPAWN_DUP2, to_chrome_r, 3), (os.POSIX_SPAWN_DUP2, from_chrome_w, 4)])
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._buffer = b""
        self._next_id = 0
        self.events: list[dict] = []
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target,
                                 flatten=True)["sessionId"]

    def _send(self, message: dict) -> None:
        os.write(self._to_chrome, json.dumps(message).encode() + b"\0")

    def _read(self, timeout_s: float) -> dict | None:
        while b"\0" not in self._buffer:
            ready, _, _ = select.select([self._from_chrome], [], [], timeout_s)
            if not ready:
                return None
            chunk = os.read(self._from_chrome, 1 << 20)
            if not chunk:
                raise CdpError("Chromium closed the debugging pipe")
            self._buffer += chunk
        raw, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(raw)

    def call(self, method: str, session: bool = False, timeout_s: float = 30.0, **params):
        """Send one command and wait for its reply; events seen meanwhile are kept."""
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params}
        if session:
            message["sessionId"] = self.session
        self._send(message)
        deadline = time.monotonic() + timeout_s
        while True:
            reply = self._read(max(deadline - time.monotonic(), 0.0))
            if reply is None:
                raise CdpError(f"{method}: no reply in {timeout_s} s")
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise CdpError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def page(self, method: str, **params):
        return self.call(method, session=True, **params)

    def wait_event(self, name: str, timeout_s: float = 30.0) -> dict:
        """The first event ``name`` (already seen or still to come)."""
        deadline = time.monotonic() + timeout_s
        while True:
            for e in self.events:
                if e.get("method") == name:
                    return e
            message = self._read(max(deadline - time.monotonic(), 0.0))
            if message is None:
                raise CdpError(f"no {name} event in {timeout_s} s")
            self.events.append(message)

    def evaluate(self, expression: str):
        r = self.page("Runtime.evaluate", expression=expression, returnByValue=True,
                      awaitPromise=True)
        if "exceptionDetails" in r:
            raise CdpError(f"{expression}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout_s=5)
        except (CdpError, OSError):
            pass
        deadline = time.monotonic() + 10
        while os.waitpid(self.pid, os.WNOHANG) == (0, 0):
            if time.monotonic() > deadline:
                os.kill(self.pid, signal.SIGKILL)
                os.waitpid(self.pid, 0)
                break
            time.sleep(0.05)
        os.close(self._to_chrome)
        os.close(self._from_chrome)

"""Screenshots of recordings as the viewer opens them, for the README: no clicks, no display.

    python -m eval.screenshots RECORDING.rrd... [--out docs] [--wait-s 60]

Each recording is served with ``rerun --serve-web`` on 127.0.0.1 and opened in headless
Chromium (Debian's ``chromium``; WebGL through SwiftShader, since WebGPU finds no adapter
there and the viewer falls back to WebGL2), driven over the DevTools protocol on a pipe. The
page is captured after ``--wait-s`` seconds (on a busy 2-core machine SwiftShader takes up to
a minute to show a 30-minute run; before that the viewer shows its welcome page) into
``OUT/<recording's name>.png`` (``train.rrd`` → ``train.png``). Everything started is
stopped again. For people refreshing the pictures; no test runs it.
"""

from __future__ import annotations

import argparse
import base64
import fcntl
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

from twin.cli import positive, user_errors_reported
from twin.files import written_atomically

#: Chromium headless with software WebGL, quiet and offline (the machine has no internet).
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",  # as root
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--remote-debugging-pipe",
)


def chromium_executable() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def served(recording: Path):
    """``rerun --serve-web recording`` on 127.0.0.1: yields the web viewer's URL."""
    grpc_port, web_port = free_port(), free_port()
    command = [sys.executable, "-m", "rerun_cli", "--serve-web", "--bind", "127.0.0.1"]
    command += ["--port", str(grpc_port), "--web-viewer-port", str(web_port), str(recording)]
    server = subprocess.Popen(
        command,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # its own process group: the CLI wrapper and the viewer binary
    )
    try:
        _wait_for_port(web_port, server)
        _wait_for_port(grpc_port, server)
        proxy = f"rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc_port}%2Fproxy"
        yield f"http://127.0.0.1:{web_port}/?url={proxy}"
    finally:
        _stop(server)


class Chromium:
    """Headless Chromium on a page, driven by DevTools commands over ``--remote-debugging-pipe``
    (NUL-terminated JSON on file descriptors 3 and 4)."""

    def __init__(self, url: str, width: int, height: int):
        executable = chromium_executable()
        if executable is None:
            raise FileNotFoundError("chromium is not installed (apt-get install chromium)")
        self.profile = tempfile.mkdtemp(prefix="screenshots-chromium-")
        commands_read, self._commands = os.pipe()
        self._events, events_write = os.pipe()
        flags = [*CHROMIUM_FLAGS, f"--user-data-dir={self.profile}"]
        flags.append(f"--window-size={width},{height}")

        def pipes_as_3_and_4():  # via descriptors above both, whatever numbers the pipes got
            commands, events = (
                fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in (commands_read, events_write)
            )
            os.dup2(commands, 3)
            os.dup2(events, 4)

        self.process = subprocess.Popen(
            [executable, *flags, url],
            preexec_fn=pipes_as_3_and_4,
            pass_fds=(3, 4),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        os.close(commands_read)
        os.close(events_write)
        self._buffer = b""
        self._id = 0
        try:
            self._open_page(width, height)
        except BaseException:
            self.close()
            raise

    def _open_page(self, width: int, height: int) -> None:
        """Attach to the page Chromium opened and give it exactly ``width`` × ``height``."""
        targets = self.call("Target.getTargets")["targetInfos"]
        page = next(target for target in targets if target["type"] == "page")
        attached = self.call("Target.attachToTarget", targetId=page["targetId"], flatten=True)
        self._session = attached["sessionId"]
        self.call(
            "Emulation.setDeviceMetricsOverride",
            self._session,
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )

    def call(self, method: str, session: str | None = None, **params) -> dict:
        """One DevTools command; its result (events in between are skipped)."""
        self._id += 1
        message = {"id": self._id, "method": method, "params": params}
        if session is not None:
            message["sessionId"] = session
        os.write(self._commands, json.dumps(message).encode() + b"\0")
        while True:
            while b"\0" not in self._buffer:
                chunk = os.read(self._events, 1 << 20)
                if not chunk:
                    raise RuntimeError(f"chromium closed the pipe during {method}")
                self._buffer += chunk
            text, self._buffer = self._buffer.split(b"\0", 1)
            reply = json.loads(text)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    def screenshot(self, path: Path) -> None:
        """The page as PNG, written atomically."""
        data = self.call("Page.captureScreenshot", self._session, format="png")["data"]
        with written_atomically(path) as partial:
            partial.write_bytes(base64.b64decode(data))

    def close(self) -> None:
        try:
            self.call("Browser.close")
            self.process.wait(timeout=10)
        except (OSError, RuntimeError, subprocess.TimeoutExpired):
            pass
        _stop(self.process)
        os.close(self._commands)
        os.close(self._events)
        shutil.rmtree(self.profile, ignore_errors=True)


def screenshot(recording: Path, path: Path, *, width: int, height: int, wait_s: float) -> None:
    """``recording`` as the web viewer opens it, captured after ``wait_s`` into ``path``."""
    with served(recording) as url:
        browser = Chromium(url, width, height)
        try:
            time.sleep(wait_s)  # loading the viewer and the recording; SwiftShader is slow
            browser.screenshot(path)
        finally:
            browser.close()


def _wait_for_port(port: int, process: subprocess.Popen, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"rerun --serve-web exited with status {process.returncode}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout_s} s")


def _stop(process: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """Stop ``process`` and its process group (started in a session of its own, so that the
    group is what it started: the rerun CLI wrapper and its viewer binary, or Chromium and
    its helpers), and wait until the group is gone (SIGKILL after ``timeout_s``)."""
    group = process.pid
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(group, sig)
        except ProcessLookupError:
            break
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            process.poll()  # reaps the leader; the others are reaped by whoever adopts them
            try:
                os.killpg(group, 0)
            except ProcessLookupError:
                return
            time.sleep(0.1)


def main(argv: list[str] | None = None) -> list[Path]:
    parser = argparse.ArgumentParser(
        prog="python -m eval.screenshots",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("recordings", nargs="+", type=Path, help=".rrd files")
    parser.add_argument("--out", type=Path, default=Path("docs"), help="directory of the PNGs")
    parser.add_argument("--width", type=positive(int), default=1600, help="window width [px]")
    parser.add_argument("--height", type=positive(int), default=1000, help="window height [px]")
    parser.add_argument(
        "--wait-s", type=positive(float), default=60.0, help="time to let the viewer load [s]"
    )
    args = parser.parse_args(argv)
    for recording in args.recordings:
        if not recording.is_file():
            parser.error(f"no such recording: {recording}")
    if chromium_executable() is None:
        parser.error("chromium is not installed (apt-get install chromium)")
    written = []
    with user_errors_reported(parser):
        args.out.mkdir(parents=True, exist_ok=True)
        for recording in args.recordings:
            path = args.out / f"{recording.stem}.png"
            screenshot(recording, path, width=args.width, height=args.height, wait_s=args.wait_s)
            print(path)
            written.append(path)
    return written


if __name__ == "__main__":
    main()

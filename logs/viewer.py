"""The Rerun viewer as a process: the check that a live view can work before anything is
opened, and the served web viewer (``rerun --serve-web``) started, found ready, and
stopped with everything it started. No Rerun SDK here: the view itself is
:mod:`logs.rerun_view`.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from urllib.parse import quote

from logs.errors import LogError


def check_mode(mode: str) -> None:
    """Refuse, before anything is opened, a live view that cannot work: ``spawn`` with no
    display to show a viewer on (it would wait for ever), a file not ending in .rrd."""
    if mode == "spawn":
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                     or os.environ.get("WAYLAND_DISPLAY")):
            raise LogError("spawn", "no display to open a Rerun viewer on ($DISPLAY and "
                           "$WAYLAND_DISPLAY are unset): use serve and open its URL in a "
                           "browser, or write a .rrd")
    elif mode != "serve" and not mode.endswith(".rrd"):
        raise LogError(mode, "expected spawn, serve or a file ending in .rrd")


class Served:
    """A Rerun web viewer and gRPC proxy in its own process (the ``rerun`` of this
    environment), bound to ``bind`` on ``grpc_port`` and ``web_port`` (the caller picks
    free ones); ``ready()`` tells when it listens. It keeps serving until :meth:`stop`."""

    def __init__(self, bind: str, grpc_port: int, web_port: int, ready: Callable[[], bool],
                 timeout: float = 20.0) -> None:
        binary = _rerun_binary()
        self.host = "127.0.0.1" if bind in ("0.0.0.0", "::") else bind
        self.grpc_port, self.web_port = grpc_port, web_port
        self.proc = subprocess.Popen(
            [binary, "--serve-web", "--bind", bind, "--port", str(self.grpc_port),
             "--web-viewer-port", str(self.web_port), "--server-memory-limit", "2GiB"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
            preexec_fn=_die_with_parent)
        deadline = time.monotonic() + timeout
        while not ready():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise LogError("serve", f"the Rerun server did not start on {bind}:"
                               f"{self.grpc_port}")
            time.sleep(0.1)

    @property
    def grpc_uri(self) -> str:
        return f"rerun+http://{self.host}:{self.grpc_port}/proxy"

    @property
    def url(self) -> str:
        """The web viewer, connected to this recording's stream."""
        return f"http://{self.host}:{self.web_port}/?url={quote(self.grpc_uri, safe='')}"

    def stop(self) -> None:
        """The server and anything it started (its own process group)."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)


def _rerun_binary() -> str:
    """The viewer binary itself (the rerun-sdk wheel's ``rerun_cli``), not its Python
    launcher, so that stopping it stops the server; else ``rerun`` on PATH."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).parent / "rerun"
        if exe.exists():
            return str(exe)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise LogError("serve", "no rerun executable (rerun-sdk's rerun_cli) or on PATH")
    return found


def _die_with_parent() -> None:
    """In the child: SIGTERM when the flight's process dies, even by SIGKILL (Linux)."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # SET_PDEATHSIG

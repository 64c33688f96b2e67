"""The live view: a run's nodes stream to one rerun gRPC proxy, and viewers connect to that.

``hil run --live`` hosts the proxy: rerun's own server (``rerun --serve-grpc``), bound to
loopback unless ``--live HOST:PORT`` says otherwise (rerun's default is every interface).
Every node sends its data there besides writing its file (``Recording(..., live=URL)``), and
the proxy keeps what came, up to ``MEMORY_LIMIT``, for viewers that connect late: a viewer
opened halfway through sees the run from its start. The nodes talk to the proxy only, so a
viewer that is closed, killed or never opened costs them nothing; should the proxy itself go,
each node says so once and writes its file as before.

A run on udp_multicast happens in a private network namespace, whose loopback the host's
viewer cannot reach: the proxy runs in there, and the ``hil run`` outside forwards the same
port into it (``hil.bus.netns.PortForward``), so the viewer's command is the same either way.
"""

from __future__ import annotations

import errno
import os
import re
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from hil.errors import ConfigError, HilError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 9877  # rerun's own viewer listens on 9876: a viewer already open there does not clash
MEMORY_LIMIT = "1GiB"  # what the proxy keeps for late viewers (a run's recording is 5-50 MB); then the oldest goes
START_TIMEOUT_S = 60.0  # a loaded 2-core machine can take tens of seconds to page in the 100 MB binary
LINGER_S = 2.0  # after the last send, for the proxy to pass it on to the viewers before it goes
_ANY = ("0.0.0.0", "::", "")
_ANSI = re.compile(r"\x1b\[[0-9;]*m")  # rerun's log colours


@dataclass(frozen=True)
class Endpoint:
    """Where the proxy listens."""

    host: str
    port: int
    relayed: bool = False  # a run's namespace: the hil run outside listens for the viewers, and announced it

    @property
    def url(self) -> str:
        """What a node or a viewer on this machine connects to."""
        host = DEFAULT_HOST if self.host in _ANY else self.host
        return f"rerun+http://{f'[{host}]' if ':' in host else host}:{self.port}/proxy"

    def viewer_command(self) -> str:
        return f"rerun --connect {self.url}"

    def __str__(self) -> str:
        return f"[{self.host}]:{self.port}" if ":" in self.host else f"{self.host}:{self.port}"


def parse_endpoint(text: str | None, option: str = "--live") -> Endpoint:
    """``[HOST:]PORT`` (``[::1]:PORT`` for IPv6); empty: 127.0.0.1:9877."""
    text = (text or "").strip()
    if not text:
        return Endpoint(DEFAULT_HOST, DEFAULT_PORT)
    host, sep, port = text.rpartition(":")
    host = host.strip("[]") if sep else DEFAULT_HOST
    if not port.isdigit() or not 0 < int(port) < 65536 or (sep and not host):
        raise ConfigError(option, "endpoint", "[HOST:]PORT, e.g. 9877 or 127.0.0.1:9877 (HOST 0.0.0.0: every interface)", text)
    return Endpoint(host, int(port))


def node_url(text: str, option: str = "--live") -> str:
    """A node's ``--live``: a rerun gRPC URL (``rerun+http://HOST:PORT/proxy``, what ``rerun``
    prints when it starts) or ``[HOST:]PORT``."""
    if "://" not in text:
        return parse_endpoint(text, option).url
    scheme, _, rest = text.partition("://")
    if scheme not in ("rerun", "rerun+http", "rerun+https") or not rest.endswith("/proxy"):
        raise ConfigError(option, "URL", "rerun+http://HOST:PORT/proxy (or rerun://, rerun+https://), or [HOST:]PORT", text)
    return text


def check_free(ep: Endpoint, option: str = "--live") -> None:
    """The port can be listened on here: one line, before anything starts, if not."""
    family = socket.AF_INET6 if ":" in ep.host else socket.AF_INET
    try:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.bind((ep.host, ep.port))
    except OSError as exc:
        why = "in use (a viewer, or another run's live view?)" if exc.errno == errno.EADDRINUSE else exc.strerror or str(exc)
        raise ConfigError(option, "endpoint", "a free port for the live view (--live PORT picks another)", f"{ep}: {why}") from None


class Proxy:
    """rerun's gRPC server as a child process of the run, its output in ``log``."""

    def __init__(self, ep: Endpoint, log: Path):
        from hil.nodes.lifetime import die_with_parent
        from hil.recording.viewer import viewer_binary

        check_free(ep)
        self.endpoint = ep
        self.log = Path(log)
        cmd = [viewer_binary(), "--serve-grpc", "--bind", ep.host or "0.0.0.0", "--port", str(ep.port),
               "--server-memory-limit", MEMORY_LIMIT]  # fmt: skip
        with open(self.log, "w") as out:
            self.proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
                                         preexec_fn=die_with_parent, env={**os.environ, "RERUN_ANALYTICS": "false"})  # fmt: skip
        try:
            self._wait_listening()
        except BaseException:
            self.stop()
            raise

    def _wait_listening(self) -> None:
        host = DEFAULT_HOST if self.endpoint.host in _ANY else self.endpoint.host
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            if self.proc.poll() is not None:
                raise HilError(f"the live view's proxy (rerun --serve-grpc on {self.endpoint}) ended at once, exit "
                               f"{self.proc.returncode}: {self.tail()}")  # fmt: skip
            try:
                socket.create_connection((host, self.endpoint.port), timeout=1.0).close()
                return
            except OSError:
                if time.monotonic() > deadline:
                    raise HilError(f"the live view's proxy did not listen on {self.endpoint} within {START_TIMEOUT_S:.0f} s: "
                                   f"{self.tail()}") from None  # fmt: skip
                time.sleep(0.05)

    def tail(self) -> str:
        try:
            text = _ANSI.sub("", self.log.read_text(errors="replace"))
        except OSError:
            return "no output"
        return " | ".join(text.strip().splitlines()[-2:])[-400:] or "no output"

    def stop(self, linger_s: float = 0.0) -> str | None:
        """End it, ``linger_s`` after the last send; what went wrong before, if it had ended by itself."""
        early = None if self.proc.poll() is None else f"it ended during the run (exit {self.proc.returncode}): {self.tail()}"
        if self.proc.poll() is None:
            try:
                self.proc.wait(linger_s)
            except subprocess.TimeoutExpired:
                pass
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return early


def free_port(host: str = DEFAULT_HOST) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def saving_viewer(url: str, path: Path) -> subprocess.Popen:
    """rerun's viewer, headless, connected to ``url`` and saving what it gets to ``path`` (a
    stand-in for a user's viewer: the bench and the tests); it stops when its stream ends, and
    says what it did in ``path`` + ``.log``. ``--port 0``: a viewer also listens for SDKs, and
    rerun's default of 9876 (``auto``: 9876 unless taken) races with any other viewer started
    at the same moment, or with a user's own viewer."""
    from hil.recording.viewer import viewer_binary

    with open(log_of(path), "w") as log:
        return subprocess.Popen([viewer_binary(), "--connect", url, "--save", str(path), "--bind", DEFAULT_HOST, "--port", "0"],
                                stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env={**os.environ, "RERUN_ANALYTICS": "false", "RUST_LOG": "info"})  # fmt: skip


def log_of(path: Path) -> Path:
    """Where a saving viewer's output goes."""
    return Path(path).with_name(Path(path).name + ".log")


def announce(ep: Endpoint) -> None:
    """Said once the endpoint listens: a viewer started on it from now on connects."""
    print(f"hil run: live view on {ep}: watch with  {ep.viewer_command()}  (a viewer opened late sees the run from its "
          "start)", file=sys.stderr, flush=True)  # fmt: skip


def send_layout(url: str, recording_id: str, blueprint) -> None:
    """The run's layout to the viewers first, so the view they get is the review's."""
    from hil.recording.stream import Recording

    view = Recording(None, recording_id, url)
    try:
        view.blueprint(blueprint)
    finally:
        view.close()

"""Private network namespaces that confine ``udp_multicast`` to loopback.

python-can's UDP multicast bus binds on every interface of the namespace it runs in, so on the
host it would put rig frames on the LAN. A namespace made by ``unshare -n`` holds only ``lo``;
with multicast on and a route for 224.0.0.0/4 the frames go nowhere but between the processes
in it.

Which interfaces exist is read from the process's own namespace (``socket.if_nameindex``), not
from ``/sys/class/net``: sysfs keeps showing the namespace it was mounted in, so after
``unshare -n`` it still lists the host's interfaces.

Run as a module, ``python -m hil.bus.netns CMD...`` is the prelude the child of ``unshare -n``
runs: it sets up loopback multicast and then execs CMD.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time

from hil.errors import BusError

ENV_MARKER = "HIL_NETNS"
MULTICAST_ROUTE = "224.0.0.0/4"

_unshare: str | None = None  # its path, once a probe has shown it works here


def interfaces() -> list[str]:
    """Names of the network interfaces of this process's network namespace."""
    return sorted(name for _, name in socket.if_nameindex())


def in_private_netns() -> bool:
    """True when ``lo`` is the only interface, so nothing bound here can reach another host."""
    return interfaces() == ["lo"]


def _ip(*args: str) -> None:
    try:
        p = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError) as exc:
        raise BusError(f"ip {' '.join(args)}: {exc}") from None
    if p.returncode != 0:
        raise BusError(f"ip {' '.join(args)}: {p.stderr.strip() or f'exit {p.returncode}'}")


def setup_loopback_multicast() -> None:
    """Bring ``lo`` up with multicast and route the IPv4 multicast range through it.

    Idempotent (``ip route replace``). Raises BusError outside a private namespace, before
    running any ``ip`` command, so it can never change the host's interfaces.
    """
    if not in_private_netns():
        raise BusError(
            f"refusing to configure multicast on interfaces {', '.join(interfaces())}: "
            "only inside a private network namespace whose only interface is lo (unshare -n)"
        )
    _ip("link", "set", "lo", "up")
    _ip("link", "set", "lo", "multicast", "on")
    _ip("route", "replace", MULTICAST_ROUTE, "dev", "lo")


def _check_unshare() -> str:
    # Probe once: a refused unshare inside the real command would look like that command failing.
    global _unshare
    if _unshare is None:
        path = shutil.which("unshare")
        if path is None:
            raise BusError("cannot make a private network namespace: the unshare command (util-linux) is not installed")
        p = subprocess.run([path, "-n", "true"], capture_output=True, text=True, timeout=10)
        if p.returncode != 0:
            who = "not root" if os.geteuid() != 0 else "root, but the kernel or a sandbox forbids it"
            raise BusError(f"cannot make a private network namespace ({who}): unshare -n: {p.stderr.strip()}")
        _unshare = path
    return _unshare


def _prelude(cmd: list[str], env_marker: str) -> tuple[list[str], dict[str, str]]:
    return [_check_unshare(), "-n", sys.executable, "-m", "hil.bus.netns", "--", *cmd], {env_marker: "1"}


def run_in_private_netns(cmd: list[str], **popen_kwargs) -> subprocess.CompletedProcess:
    """Run ``cmd`` in a fresh namespace with loopback multicast set up (``subprocess.run``).

    Keyword arguments go to ``subprocess.run``; ``env`` (default: this process's) gets the
    marker ``HIL_NETNS=1``. Raises BusError if ``unshare -n`` is not permitted.
    """
    full, marker = _prelude(list(cmd), ENV_MARKER)
    env = popen_kwargs.get("env")
    popen_kwargs["env"] = {**(os.environ if env is None else env), **marker}
    return subprocess.run(full, **popen_kwargs)


def reexec_in_private_netns(argv: list[str], env_marker: str = ENV_MARKER, relay: PortForward | None = None) -> int:
    """Run ``hil`` with ``argv`` again inside a fresh private namespace; return its exit code.

    SIGTERM, SIGINT and SIGHUP to this process are passed on to the child, which decides
    what to do (``hil run`` stops its nodes in order); this process exits with the child's
    status once it has ended, so nothing of the run outlives it. ``relay``: a port here,
    joined to the same port of the child's loopback for as long as it runs (a live view).
    """
    if os.environ.get(env_marker):
        # The marker says we are the re-executed child; a second re-exec would loop.
        raise BusError(f"{env_marker} is set but this process is not in a private network namespace")
    # its own process group: a Ctrl-C on the terminal reaches it once, through this process
    from hil.nodes.process import die_with_parent  # and it goes when this process goes, however

    try:
        full, marker = _prelude([sys.executable, "-m", "hil.cli", *argv], env_marker)
        child = subprocess.Popen(full, env={**os.environ, **marker}, start_new_session=True, preexec_fn=die_with_parent)
    except BaseException:
        if relay is not None:
            relay.close()
        raise
    if relay is not None:
        relay.start(child.pid)
    restore = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            restore[sig] = signal.signal(sig, lambda s, f: child.send_signal(s) if child.poll() is None else None)
    try:
        code = child.wait()
    finally:
        for sig, handler in restore.items():
            signal.signal(sig, handler)
        if relay is not None:
            relay.close()
    return 128 - code if code < 0 else code


CLONE_NEWNET = 0x40000000
JOIN_TIMEOUT_S = 60.0  # a viewer that connects before the run's side listens waits this long
DRAIN_S = 5.0


class PortForward:
    """A TCP port here joined to 127.0.0.1 of another process's network namespace: each
    connection accepted here gets a thread that moves itself into that namespace (``setns``
    acts on the calling thread only; a socket stays in the namespace it was made in), connects
    there, and copies bytes both ways until either side closes."""

    def __init__(self, host: str, port: int):
        from hil.errors import ConfigError

        self.port = port
        try:
            self._listener = socket.create_server((host, port), family=socket.AF_INET6 if ":" in host else socket.AF_INET)
        except OSError as exc:
            raise ConfigError("--live", "endpoint", "a free port for the live view (--live PORT picks another)",
                              f"{host}:{port}: {exc.strerror or exc}") from None  # fmt: skip
        self._socks: list[socket.socket] = []
        self._pumps: list[threading.Thread] = []
        self._closed = False
        self.pid = 0

    def start(self, pid: int) -> None:
        self.pid = pid
        threading.Thread(target=self._accept, name="port-forward", daemon=True).start()

    def _accept(self) -> None:
        while not self._closed:
            try:
                conn, _ = self._listener.accept()
            except OSError:
                return  # closed
            self._socks.append(conn)
            threading.Thread(target=self._join, args=(conn,), name="port-forward-conn", daemon=True).start()

    def _join(self, conn: socket.socket) -> None:
        try:
            inner = self._connect_inside()
        except OSError as exc:
            print(f"hil: live view: no way into the run's namespace ({exc}); the run goes on", file=sys.stderr, flush=True)
            conn.close()
            return
        self._socks.append(inner)
        back = threading.Thread(target=_pump, args=(inner, conn), daemon=True)
        self._pumps.append(back)  # inside to here: what close() lets finish
        back.start()
        _pump(conn, inner)

    def _connect_inside(self) -> socket.socket:
        deadline = time.monotonic() + JOIN_TIMEOUT_S
        mine = os.stat("/proc/thread-self/ns/net").st_ino
        theirs = f"/proc/{self.pid}/ns/net"
        while os.stat(theirs).st_ino == mine:  # the child has not unshared yet
            if time.monotonic() > deadline or self._closed:
                raise OSError(f"process {self.pid} never left this namespace")
            time.sleep(0.05)
        fd = os.open(theirs, os.O_RDONLY)
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.setns(fd, CLONE_NEWNET) != 0:
                raise OSError(ctypes.get_errno(), f"setns into {theirs}: {os.strerror(ctypes.get_errno())}")
        finally:
            os.close(fd)
        while True:  # the run's side (its proxy) may not listen yet
            try:
                return socket.create_connection(("127.0.0.1", self.port), timeout=2.0)
            except OSError:
                if time.monotonic() > deadline or self._closed:
                    raise
                time.sleep(0.1)

    def close(self, drain_s: float = DRAIN_S) -> None:
        """Stop listening; the bytes still coming out of the namespace (its side has closed)
        get ``drain_s`` to reach the viewers, then every socket goes."""
        self._closed = True
        try:
            self._listener.close()
        except OSError:
            pass
        deadline = time.monotonic() + drain_s
        for pump in list(self._pumps):
            pump.join(max(0.0, deadline - time.monotonic()))
        for s in self._socks:
            try:
                s.close()
            except OSError:
                pass


def _pump(src: socket.socket, dst: socket.socket) -> None:
    src.settimeout(None)
    try:
        while data := src.recv(1 << 16):
            dst.sendall(data)
    except OSError:
        pass
    for s in (src, dst):  # either side gone: the other is told, both threads end
        try:
            s.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass


def _main(argv: list[str]) -> int:
    if argv[:1] == ["--"]:
        argv = argv[1:]
    if not argv:
        print("usage: python -m hil.bus.netns [--] CMD [ARG...]", file=sys.stderr)
        return 2
    try:
        setup_loopback_multicast()
    except BusError as exc:
        print(f"hil.bus.netns: error: {exc}", file=sys.stderr)
        return 2
    try:
        os.execvp(argv[0], argv)
    except OSError as exc:
        print(f"hil.bus.netns: error: {argv[0]}: {exc}", file=sys.stderr)
    return 127


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))

"""Private network namespaces that confine ``udp_multicast`` to loopback.

python-can's UDP multicast bus binds on every interface of the namespace it runs in, so on the
host it would put rig frames on the LAN. A namespace made by ``unshare -n`` holds only ``lo``;
with multicast on and a route for 224.0.0.0/4 the frames go nowhere but between the processes
in it. An ordinary user gets the same with ``unshare -rn`` (a user namespace of its own too,
where the kernel allows unprivileged ones), which the rig takes where ``-n`` is refused.

Which interfaces exist is read from the process's own namespace (``socket.if_nameindex``), not
from ``/sys/class/net``: sysfs keeps showing the namespace it was mounted in, so after
``unshare -n`` it still lists the host's interfaces.

Run as a module, ``python -m hil.bus.netns CMD...`` is the prelude the child of ``unshare -n``
runs: it sets up loopback multicast and then execs CMD.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

from hil.errors import BusError

ENV_MARKER = "HIL_NETNS"
MULTICAST_ROUTE = "224.0.0.0/4"

_unshare: list[str] | None = None  # the command that makes a namespace here, once a probe has shown it works

# what to do where no namespace can be made: the kernel's switches for unprivileged user
# namespaces (Debian's and Ubuntu's own, then AppArmor's on Ubuntu 23.10 and later)
NO_NAMESPACE_ADVICE = ("allow unprivileged user namespaces (sysctl -w kernel.unprivileged_userns_clone=1; on Ubuntu "
                       "also kernel.apparmor_restrict_unprivileged_userns=0), or run as root, or use a CAN "
                       "interface instead: --bus socketcan:vcan0")  # fmt: skip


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


def _check_unshare() -> list[str]:
    """``unshare -n`` where this process may make a network namespace (root), else ``unshare
    -rn``: a user namespace of its own too, in which this user is root, as an ordinary user may
    make wherever the kernel allows unprivileged user namespaces (Debian's, Ubuntu's and
    Fedora's default). Probed once: a refused unshare inside the real command would look like
    that command failing."""
    global _unshare
    if _unshare is None:
        path = shutil.which("unshare")
        if path is None:
            raise BusError("cannot make a private network namespace: the unshare command (util-linux) is not installed")
        said = []
        for flags in (["-n"], ["-r", "-n"]):
            p = subprocess.run([path, *flags, "true"], capture_output=True, text=True, timeout=10)
            if p.returncode == 0:
                _unshare = [path, *flags]
                break
            said.append(f"unshare {' '.join(flags)}: {p.stderr.strip() or f'exit {p.returncode}'}")
        else:
            who = "not root" if os.geteuid() != 0 else "root, but the kernel or a sandbox forbids it"
            raise BusError(f"cannot make a private network namespace ({who}): {'; '.join(said)}. "
                           f"To run on udp_multicast: {NO_NAMESPACE_ADVICE}")  # fmt: skip
    return _unshare


def _prelude(cmd: list[str], env_marker: str) -> tuple[list[str], dict[str, str]]:
    return [*_check_unshare(), sys.executable, "-m", "hil.bus.netns", "--", *cmd], {env_marker: "1"}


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
    from hil.nodes.lifetime import die_with_parent  # and it goes when this process goes, however

    try:
        full, marker = _prelude([sys.executable, "-m", "hil.cli", *argv], env_marker)
        bridge = {} if relay is None else relay.env()
        child = subprocess.Popen(full, env={**os.environ, **marker, **bridge}, start_new_session=True, preexec_fn=die_with_parent)
    except BaseException:
        if relay is not None:
            relay.close()
        raise
    if relay is not None:
        relay.start()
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


JOIN_TIMEOUT_S = 60.0  # a viewer that connects before the run's side listens waits this long
DRAIN_S = 5.0
BRIDGE_ENV = "HIL_LIVE_BRIDGE"  # the Unix socket the run's side listens on, handed to the re-executed child


class _Relay:
    """Connections accepted on ``_listener``, each joined to a connection ``_connect`` makes,
    bytes pumped both ways until either side closes. ``close`` lets what the far side sent
    last (the pumps toward the accepted side) drain for ``drain_s``, then every socket goes."""

    _listener: socket.socket
    _name = "relay"

    def __init__(self):
        self._socks: list[socket.socket] = []
        self._pumps: list[threading.Thread] = []
        self._closed = False

    def start(self) -> None:
        threading.Thread(target=self._accept, name=self._name, daemon=True).start()

    def _connect(self) -> socket.socket:
        raise NotImplementedError

    def _unreachable(self, exc: OSError) -> None:
        """The far side never answered this connection (it is closed: the viewer sees its end)."""

    def _accept(self) -> None:
        while not self._closed:
            try:
                conn, _ = self._listener.accept()
            except OSError:
                return  # closed
            self._socks.append(conn)
            threading.Thread(target=self._join, args=(conn,), name=f"{self._name}-conn", daemon=True).start()

    def _join(self, conn: socket.socket) -> None:
        try:
            inner = _connect_retrying(self._connect, lambda: self._closed)
        except OSError as exc:
            self._unreachable(exc)
            conn.close()
            return
        self._socks.append(inner)
        back = threading.Thread(target=_pump, args=(inner, conn), daemon=True)
        self._pumps.append(back)  # far side to here: what close() lets finish
        back.start()
        _pump(conn, inner)

    def close(self, drain_s: float = DRAIN_S) -> None:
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


class PortForward(_Relay):
    """A TCP port here joined to 127.0.0.1 of a run's private network namespace. A network
    namespace does not divide the file system, so the two sides meet at a Unix socket in a
    folder of this process's: the run's side (``Bridge``, in the child, told the socket's path
    by ``BRIDGE_ENV``) listens there and connects on to its own loopback. Nothing here has to
    enter the child's namespace, which an ordinary user may not do (``setns`` needs
    CAP_SYS_ADMIN where this process lives), so the live view works with and without root."""

    _name = "port-forward"

    def __init__(self, host: str, port: int):
        from hil.errors import ConfigError

        super().__init__()
        self.port = port
        try:
            self._listener = socket.create_server((host, port), family=socket.AF_INET6 if ":" in host else socket.AF_INET)
        except OSError as exc:
            raise ConfigError("--live", "endpoint", "a free port for the live view (--live PORT picks another)",
                              f"{host}:{port}: {exc.strerror or exc}") from None  # fmt: skip
        self._dir = tempfile.mkdtemp(prefix="hil-live-")  # short: a Unix socket's path has 107 bytes at most
        self.path = os.path.join(self._dir, "bridge")

    def env(self) -> dict[str, str]:
        """What the child is started with, so that its ``Bridge`` listens where this connects."""
        return {BRIDGE_ENV: self.path}

    def _connect(self) -> socket.socket:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            s.connect(self.path)
        except OSError:
            s.close()
            raise
        return s

    def _unreachable(self, exc: OSError) -> None:
        print(f"hil: live view: no way into the run's namespace ({exc}); the run goes on", file=sys.stderr, flush=True)

    def close(self, drain_s: float = DRAIN_S) -> None:
        """Stop listening; the bytes still coming out of the namespace (its side has closed)
        get ``drain_s`` to reach the viewers, then every socket goes."""
        super().close(drain_s)
        shutil.rmtree(self._dir, ignore_errors=True)


class Bridge(_Relay):
    """The run's side of a ``PortForward``: the Unix socket at ``path`` joined to
    127.0.0.1:``port`` of this namespace (the live view's proxy), one pair of pumps a viewer.
    Started at once; closed after the proxy has gone."""

    _name = "live-bridge"

    def __init__(self, path: str, port: int):
        super().__init__()
        self.port = port
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._listener.bind(path)
        self._listener.listen()
        self.start()

    @classmethod
    def from_env(cls, port: int) -> Bridge | None:
        path = os.environ.get(BRIDGE_ENV)
        return None if not path else cls(path, port)

    def _connect(self) -> socket.socket:  # the proxy may not listen yet: retried
        return socket.create_connection(("127.0.0.1", self.port), timeout=2.0)


def _connect_retrying(connect, closed) -> socket.socket:
    """``connect()`` until it works, ``JOIN_TIMEOUT_S`` at most: the other side may not listen yet."""
    deadline = time.monotonic() + JOIN_TIMEOUT_S
    while True:
        try:
            return connect()
        except OSError:
            if time.monotonic() > deadline or closed():
                raise
            time.sleep(0.1)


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

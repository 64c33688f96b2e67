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

import os
import shutil
import signal
import socket
import subprocess
import sys
import threading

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


def reexec_in_private_netns(argv: list[str], env_marker: str = ENV_MARKER) -> int:
    """Run ``hil`` with ``argv`` again inside a fresh private namespace; return its exit code.

    SIGTERM, SIGINT and SIGHUP to this process are passed on to the child, which decides
    what to do (``hil run`` stops its nodes in order); this process exits with the child's
    status once it has ended, so nothing of the run outlives it.
    """
    if os.environ.get(env_marker):
        # The marker says we are the re-executed child; a second re-exec would loop.
        raise BusError(f"{env_marker} is set but this process is not in a private network namespace")
    full, marker = _prelude([sys.executable, "-m", "hil.cli", *argv], env_marker)
    # its own process group: a Ctrl-C on the terminal reaches it once, through this process
    from hil.nodes.process import die_with_parent  # and it goes when this process goes, however

    child = subprocess.Popen(full, env={**os.environ, **marker}, start_new_session=True, preexec_fn=die_with_parent)
    restore = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            restore[sig] = signal.signal(sig, lambda s, f: child.send_signal(s) if child.poll() is None else None)
    try:
        code = child.wait()
    finally:
        for sig, handler in restore.items():
            signal.signal(sig, handler)
    return 128 - code if code < 0 else code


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

"""A node started by forking ``hil run`` itself rather than by a new interpreter.

A node started as ``python -m hil.cli plant ...`` imports numpy, numba, python-can, cantools and
the plant's and controllers' modules again, each node for itself, all at once: on the host about
a second of CPU a node, in the vcan tier's micro-VM over a minute (docs/testing.md). ``hil run``
has imported all of them already when it starts its nodes, so a child forked from it starts
with them in memory and runs the node's command at once (``hil.cli.main``), as the same
``hil NODE ...`` command line would.

The child is made what a fresh process would be: its own session, SIGTERM when ``hil run``
dies (``die_with_parent``), the default signal handlers, stdout and stderr the node's log, the
channel ``hil run`` reads (``hil.nodes.channel``) among the descriptors it is given and no
other, its own environment, and none of
``hil run``'s folder locks in its books. It never returns into ``hil run``'s code: it leaves by
``os._exit`` after the exit handlers, so no ``finally`` of the launcher runs twice.

Forking is safe only from a process that runs one thread and has not loaded a library whose
native runtime cannot cross a fork, so ``can_fork`` says whether this one may;
``hil.nodes.process`` starts a new interpreter otherwise (and where ``HIL_NODE_START=exec``
asks for it).
"""

from __future__ import annotations

import atexit
import io
import os
import select
import signal
import subprocess
import sys
import threading
import time

START_ENV = "HIL_NODE_START"  # "exec": every node a new interpreter, as before forking


# rerun and pyarrow cross a fork: rerun's at-fork hook makes the child forget the parent's
# recordings (rerun/__init__.py, register_at_fork) and Arrow re-creates its thread pools in the
# child (apache/arrow#2363, #14594), so hil run imports rerun, and with it pyarrow, before it
# forks the nodes that record. A rerun stream open in hil run (a live view's layout, sent first)
# does not cross one: a hil run that has opened one starts its nodes by exec.
def can_fork() -> bool:
    streams = getattr(sys.modules.get("hil.recording.stream"), "streams_made", 0)
    return hasattr(os, "fork") and os.environ.get(START_ENV, "fork") != "exec" and threading.active_count() == 1 and not streams


class ForkedNode:
    """The parent's handle on a forked node, with what ``hil.nodes.process`` uses of a Popen:
    ``pid``, ``poll``, ``wait``, ``returncode``, ``send_signal``, ``terminate``, ``kill``."""

    def __init__(self, argv: list[str], *, log, pass_fds: tuple[int, ...], env: dict[str, str], before_exec=None):
        for stream in (sys.stdout, sys.stderr):
            stream.flush()  # else the child would write again what the parent had buffered
        pid = os.fork()
        if pid == 0:
            _child(argv, log.fileno(), pass_fds, env, before_exec)  # never returns
        self.pid = pid
        self.args = ["hil", *argv]
        self.returncode: int | None = None
        try:
            self._pidfd = os.pidfd_open(pid)
        except (AttributeError, OSError):
            self._pidfd = None  # before Linux 5.3: wait polls

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:
                return self.returncode
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
                if self._pidfd is not None:
                    os.close(self._pidfd)
                    self._pidfd = None
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                raise subprocess.TimeoutExpired(self.args, timeout)
            if self._pidfd is not None:
                select.select([self._pidfd], [], [], left)
            else:
                time.sleep(0.01 if left is None else min(0.01, left))
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def _child(argv, log_fd: int, pass_fds, env, before_exec) -> None:
    code = 1
    try:
        os.setsid()
        if before_exec is not None:
            before_exec()
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGCHLD):
            signal.signal(sig, signal.SIG_DFL)
        os.dup2(log_fd, 1)  # stdout and stderr to the node's log; its words go on the channel (pass_fds)
        os.dup2(log_fd, 2)
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        keep = {0, 1, 2, *pass_fds}
        for fd in [int(name) for name in os.listdir("/proc/self/fd")]:
            if fd not in keep:
                try:
                    os.close(fd)
                except OSError:
                    pass  # the listing's own descriptor, gone already
        sys.stdin = open(0, closefd=False)
        # buffered writers, as a new interpreter's: they finish a write a signal cut short
        sys.stdout = io.TextIOWrapper(io.BufferedWriter(io.FileIO(1, "w", closefd=False)))
        sys.stderr = io.TextIOWrapper(io.BufferedWriter(io.FileIO(2, "w", closefd=False)), line_buffering=True, errors="backslashreplace")
        os.environ.clear()
        os.environ.update(env)
        sys.argv = [sys.argv[0], *argv]
        from hil.artefacts import folder

        folder.forget_held()  # hil run's locks are its own (a lock the node needs comes in pass_fds)
        from hil import cli

        cli.end_process(cli.main(list(argv)))
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:  # noqa: BLE001 - the child's last word, whatever it is; then it goes
        import traceback

        traceback.print_exc()
    finally:
        try:
            atexit._run_exitfuncs()
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)

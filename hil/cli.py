"""``hil``: the rig's command line. One module per subcommand in ``hil/commands``."""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import sys

from hil.errors import IO_ERROR_EXIT, HilError, RunIOError
from hil.artefacts.names import RunStatus

NODE_COMMANDS = ("plant", "controller", "brake-ecu", "restbus", "record")  # the processes hil run starts


# commands that read no MF4 through python-can; those that write one (hil run's bus.mf4) write
# it through hil.artefacts.mf4, which loads python-can's MF4 module again once it is needed
NO_MF4 = ("plant", "controller", "brake-ecu", "restbus", "check", "run", "sil", "compare", "test")


def _command_word(argv: list[str]) -> str | None:
    return next((a for a in argv if not a.startswith("-")), None)


def _without_mf4(argv: list[str]) -> bool:
    """True for a command that starts without asammdf: the nodes, ``hil check``, ``run``, ``sil``,
    ``compare`` and ``test``, and ``hil record`` but to an .mf4. ``import can`` imports asammdf,
    and with it pandas, for python-can's MF4 writer: over half of a node's start-up on the host
    and about 100 s of it in the vcan tier's micro-VM (docs/testing.md), paid by every node of
    every run for nothing; ``hil run`` pays it at its end, beside its other files, where it
    writes bus.mf4."""
    command = _command_word(argv)
    if command == "record":
        return not any(a.lower().endswith(".mf4") for a in argv)
    return command in NO_MF4


def _import_can_without_asammdf() -> None:
    """``import can`` with asammdf hidden (python-can then leaves its MF4 classes unusable), then
    asammdf visible again; ``hil.artefacts.mf4`` reloads python-can's MF4 module should such a
    process write an MF4 after all."""
    if "can" in sys.modules or "asammdf" in sys.modules:
        return
    sys.modules["asammdf"] = None  # an import of it raises ImportError, which python-can expects
    try:
        import can  # noqa: F401
    finally:
        del sys.modules["asammdf"]


if _without_mf4(sys.argv[1:]) and __name__ == "__main__":
    _import_can_without_asammdf()


# every subcommand and its module in hil/commands, in the order ``hil --help`` lists them
COMMANDS = {"run": "run", "sil": "sil", "compare": "compare", "sweep": "sweep", "sweep-m": "sweep_m", "test": "test",
            "review": "review", "snapshot": "snapshot", "export": "export", "plant": "plant", "controller": "controller",
            "brake-ecu": "brake_ecu", "restbus": "restbus", "record": "record", "check": "check", "busload": "busload", "bench": "bench",
            "faults": "faults", "results": "results", "oracle": "oracle", "diag": "diag"}  # fmt: skip


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand, or of ``command``'s alone where it names one. Each
    command's module imports what it runs on (numba's kernels, rerun, matplotlib, dask...), so a
    node that imported all of them would pay for every other command at each start: on the
    host over half a second a node, in the vcan tier's micro-VM most of its start-up."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", help="show a traceback on errors")
    parser = argparse.ArgumentParser(
        prog="hil",
        description="Hardware-in-the-loop CAN test rig for aircraft runway-deceleration lateral control "
        "(Dai et al., Aerospace Science and Technology 95, 2019).",
        parents=[common],
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    names = [command] if command in COMMANDS else list(COMMANDS)
    for name in names:
        importlib.import_module(f"hil.commands.{COMMANDS[name]}").add_subparser(sub, common)
    return parser


def main(argv: list[str] | None = None) -> int:
    global _disk_failed
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(_command_word(argv)).parse_args(argv)
    args.argv = argv  # this command again (hil.commands._args.reexec)
    try:
        from hil.commands._args import fold_bus_options

        fold_bus_options(args)  # python-can's -i/-c/-b into --bus, before any command looks at it
        if args.command in NODE_COMMANDS:
            from hil.nodes.channel import stamp_output
            from hil.nodes.lifetime import name_this_process

            name_this_process(args.command)
            stamp_output()  # under hil run: its words on the channel, everything it prints to its log
        return int(args.func(args) or 0)
    except (HilError, OSError) as exc:
        if args.debug:
            raise
        io = isinstance(exc, RunIOError) or (isinstance(exc, OSError) and not isinstance(exc, HilError))
        text = str(exc) if not io or isinstance(exc, RunIOError) else _os_error(exc)
        _say(args.command, text)
        _disk_failed = io or getattr(exc, "result", {}).get("status") == RunStatus.IO_ERROR  # hil run's RunFailed
        return IO_ERROR_EXIT if io else getattr(exc, "exit_code", 2)  # 2: bad input; a run that ran and failed says its own
    except KeyboardInterrupt:
        return 130
    finally:
        from hil.artefacts.folder import release

        release()


def entry() -> None:
    """The ``hil`` command. After a disk failed, or any recording's writer gave up, exit
    handlers and threads that still want to write (rerun's flush of a recording, buffered logs)
    could hold the process for ever: it ends at once, its results already reported."""
    end_process(main())


def end_process(code: int) -> None:
    """Exit with ``code``; at once (``os._exit``) where a disk failed or a recording's writer
    gave up, whose streams must never reach rerun's ``__del__`` (hil.recording.stream)."""
    stream = sys.modules.get("hil.recording.stream")  # loaded only where a run recorded
    if _disk_failed or (stream is not None and stream.writer_failed()):
        _flush_quietly()
        os._exit(code)
    sys.exit(code)


_disk_failed = False


def _os_error(exc: OSError) -> str:
    code = errno.errorcode.get(exc.errno, "") if exc.errno else ""
    where = f"{exc.filename}: " if exc.filename else ""
    return f"an I/O error: {where}{exc.strerror or exc}{f' ({code})' if code else ''}"


def _say(command: str, text: str) -> None:
    """The error on stderr; a node also says it on hil run's channel, in case its stderr (a log
    file) is on the disk that failed."""
    line = f"hil {command}: error: {text}"
    try:
        print(line, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass
    if command in NODE_COMMANDS:
        from hil.nodes.channel import channel_fd, say

        if channel_fd() is not None:
            say("ERROR " + line)


def _flush_quietly() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass


if __name__ == "__main__":
    entry()

"""The rig's exceptions.

    HilError                      base; the CLI prints its message on one line, exit code 2
     +-- ConfigError (ValueError)  a bad scenario, DBC, mapping or bus spec: names file, key, value
     +-- BusError (OSError)        a bus could not be opened or failed while running
     +-- PeerLostError (TimeoutError)  a node stopped hearing a peer it needs
     +-- RunIOError                a file of a run could not be written (disk full, read-only,
                                   failing): names the file and the system's reason; exit 4

A corrupt, late or unknown frame is not an exception: receivers count it and go on.
"""

from __future__ import annotations

import errno


class HilError(Exception):
    """Base of every error the rig raises on purpose."""


class ConfigError(HilError, ValueError):
    """Input that does not have the expected form; the message names where and what."""

    def __init__(self, source: str, key: str, expected: str, got: object):
        self.source, self.key, self.expected, self.got = source, key, expected, got
        super().__init__(f"{source}: {key}: expected {expected}, got {got!r}")


class Said(str):
    """A description in the "got" part of a ConfigError ("an unknown key", "no such file"),
    shown as it is; any other value is shown quoted, as the file wrote it."""

    def __repr__(self) -> str:
        return str(self)


def shown(got: object) -> object:
    """A parsed TOML value for the "got" part of a message: in TOML's words, not Python's."""
    if isinstance(got, bool):
        return Said("true" if got else "false")
    if isinstance(got, dict):
        return Said("a table")
    if isinstance(got, list):
        return Said("an array")
    return got


class BusError(HilError, OSError):
    """A bus could not be opened or used."""


class PeerLostError(HilError, TimeoutError):
    """A required peer went silent for longer than its timeout."""


IO_ERROR_EXIT = 4  # a command that could not write its files: not bad input (2), not a failed run (1)


class RunIOError(HilError):
    """A file could not be written: names it, and what the system said (ENOSPC, EROFS, EIO...)."""

    exit_code = IO_ERROR_EXIT

    def __init__(self, path, exc: OSError | str):
        self.path = str(path)
        self.errno = getattr(exc, "errno", None)
        code = errno.errorcode.get(self.errno, "") if self.errno else ""
        said = getattr(exc, "strerror", None) or str(exc)
        HilError.__init__(self, f"cannot write {path}: {said}{f' ({code})' if code else ''}")

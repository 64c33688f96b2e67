"""The rig's exceptions.

    HilError                      base; the CLI prints its message on one line, exit code 2
     +-- ConfigError (ValueError)  a bad scenario, DBC, mapping or bus spec: names file, key, value
     +-- BusError (OSError)        a bus could not be opened or failed while running
     +-- PeerLostError (TimeoutError)  a node stopped hearing a peer it needs

A corrupt, late or unknown frame is not an exception: receivers count it and go on.
"""

from __future__ import annotations


class HilError(Exception):
    """Base of every error the rig raises on purpose."""


class ConfigError(HilError, ValueError):
    """Input that does not have the expected form; the message names where and what."""

    def __init__(self, source: str, key: str, expected: str, got: object):
        self.source, self.key, self.expected, self.got = source, key, expected, got
        super().__init__(f"{source}: {key}: expected {expected}, got {got!r}")


class BusError(HilError, OSError):
    """A bus could not be opened or used."""


class PeerLostError(HilError, TimeoutError):
    """A required peer went silent for longer than its timeout."""

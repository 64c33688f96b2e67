"""Compiling the hot loops: numba's ``njit``, with its on-disk cache where one can be written.

Why numba: the plant's physics step and the controllers' small numeric kernels are scalar
loops that the interpreter runs at microseconds a line; numba compiles the same Python source
to machine code (the code stays readable and testable as Python), installs as a wheel with no
compiler on the machine, and caches what it compiled next to the source (or in
``NUMBA_CACHE_DIR``), so only the first process on a machine pays the compile (a few seconds).

``NUMBA_DISABLE_JIT=1`` runs every kernel as the plain Python it is written in: the tests use
that to hold the compiled code to its source.
"""

from __future__ import annotations

import numba


def njit(fn):
    """``fn`` compiled in nopython mode, cached on disk when a cache location is writable (a
    read-only checkout, as in the micro-VM tier, only costs the compile)."""
    try:
        return numba.njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # numba: "cannot cache function ...: no locator available"
        return numba.njit(cache=False, nogil=True)(fn)

"""Compiling the hot loops: numba's ``njit``, with its on-disk cache where one can be written.

Why numba: the plant's physics step and the controllers' small numeric kernels are scalar
loops that the interpreter runs at microseconds a line; numba compiles the same Python source
to machine code (the code stays readable and testable as Python), installs as a wheel with no
compiler on the machine, and caches what it compiled, so only the first process on a machine
pays the compile (about 20 s for all kernels).

The cache lives in a folder named by a fingerprint of every source file of ``plant`` and
``controllers``, under ``NUMBA_CACHE_DIR`` (``./rig`` sets it to ``.venv/numba-cache``) or else
``~/.cache/aog-hil-rig/numba``. Numba checks a cached kernel only against its own file, not
against the files of the kernels and constants it calls: editing ``braking.py`` would leave
``mpc_qp.py``'s cached kernels reading the old layout of its numbers (this happened). A new
fingerprint is a new, empty folder, so any edit recompiles everything once.

``NUMBA_DISABLE_JIT=1`` runs every kernel as the plain Python it is written in: the tests use
that to hold the compiled code to its source.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import numba

_PACKAGES = ("plant", "controllers")


@functools.cache  # the sources do not change under a running process; a campaign asks twice
def code_fingerprint() -> str:
    """Of every source file of ``plant`` and ``controllers``: what a closed loop's result depends on."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha1()
    for pkg in _PACKAGES:
        for path in sorted((root / pkg).glob("*.py")):
            h.update(path.name.encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _cache_dir() -> str:
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "aog-hil-rig", "numba")
    return os.path.join(base, code_fingerprint())


numba.config.CACHE_DIR = _cache_dir()  # read by numba when each kernel below is decorated


def njit(fn):
    """``fn`` compiled in nopython mode, cached on disk when the cache folder is writable (where
    it is not, as on the micro-VM's read-only root without one, it only costs the compile)."""
    try:
        return numba.njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # numba: "cannot cache function ...: no locator available"
        return numba.njit(cache=False, nogil=True)(fn)

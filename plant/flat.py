"""Flat float64 arrays for the compiled kernels, laid out by one declaration.

numba compiles loops over plain arrays, not dataclasses; the arrays' layouts are still
declared once, as a frozen dataclass whose fields, in order, are the array's slots (a field
made with ``wide(n)`` takes n). ``slots`` gives the index constants the kernels read (numba
folds module-level ints into the compiled code), ``flatten`` the array from an instance, so
an index is never numbered by hand and a value is never left out.
"""

from __future__ import annotations

import dataclasses

import numpy as np


def wide(n: int):
    """A field ``n`` numbers wide (e.g. a tyre curve's B, C, E, mu0)."""
    return dataclasses.field(metadata={"width": n})


def _width(f: dataclasses.Field) -> int:
    return f.metadata.get("width", 1)


def offsets(record, skip: int = 0) -> dict[str, int]:
    """Each field's first index in the array, less ``skip`` leading fields it does not hold."""
    at, out = 0, {}
    for f in dataclasses.fields(record)[skip:]:
        out[f.name] = at
        at += _width(f)
    return out


def size(record, skip: int = 0) -> int:
    return sum(_width(f) for f in dataclasses.fields(record)[skip:])


def slots(record, *names: str, skip: int = 0) -> tuple[int, ...]:
    """The index of each named field of ``record`` (KeyError for a name it does not have)."""
    at = offsets(record, skip)
    return tuple(at[n] for n in names)


def flatten(values) -> np.ndarray:
    """An instance of a layout dataclass as its array: every field at its offset."""
    out = np.empty(size(type(values)))
    for f, at in zip(dataclasses.fields(values), offsets(type(values)).values(), strict=True):
        v = getattr(values, f.name)
        w = _width(f)
        if w == 1:
            out[at] = v
        else:
            v = np.asarray(v, dtype=float)
            if v.shape != (w,):
                raise ValueError(f"{type(values).__name__}.{f.name}: expected {w} numbers, got shape {v.shape}")
            out[at : at + w] = v
    return out

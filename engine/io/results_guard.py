"""What :mod:`.results_io` checks while it reads a results file: the file may be anyone's.

* Before anything is opened, the path must name a regular file (a FIFO or a device would
  block the open, or never end).
* Every object read is where the format puts it: a hard link (never a link into another
  file), a dataset of the format's kind and shape, its raw data inside the file (no external
  storage, no virtual dataset).
* The data a read allocates is bounded by the file's size: deflate, the format's one
  compression, expands at most :data:`DEFLATE_MAX_RATIO` times, so a file of S bytes holds at
  most ``DEFLATE_MAX_RATIO * S`` bytes of data.  The bytes every dataset declares (and the
  text its strings hold) are charged against that budget before they are read, and a file
  that declares more is refused, whatever its shapes claim.

Every refusal is a :class:`ResultsFileError`: one line naming the file, the object and what
is wrong with it.  Errors of h5py on a damaged file become one too (:func:`checked_file`).
"""

from __future__ import annotations

import contextlib
import os
import stat
from collections.abc import Iterator
from typing import NoReturn

import h5py
import numpy as np

from ..spec import Bound

#: the most one byte of deflate's output can expand to (RFC 1951: a 258-byte match in 2 bits)
DEFLATE_MAX_RATIO = 1032
#: strings are read this many at a time, each block charged before the next is read
STRING_BLOCK = 256
#: the numpy kinds of the format's numbers (``b`` is h5py's reading of an HDF5 boolean enum)
INTEGER, REAL = "biu", "biuf"


class ResultsFileError(ValueError):
    """A file that cannot be read as a results file; the message is one line naming it."""


def _size(n: float) -> str:
    """``n`` bytes as a person says them (``381.5 MiB``)."""
    if n < 1024:
        return f"{n:.0f} bytes"
    for unit in ("KiB", "MiB", "GiB"):
        n /= 1024
        if n < 1024:
            return f"{n:.1f} {unit}"
    return f"{n / 1024:.1f} TiB"


def regular_file(path) -> int:
    """The size of ``path``; a :class:`ResultsFileError` unless it is a regular file."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise ResultsFileError(f"{path}: no such file") from None
    except OSError as exc:
        raise ResultsFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        what = (
            "a directory"
            if stat.S_ISDIR(st.st_mode)
            else "a FIFO"
            if stat.S_ISFIFO(st.st_mode)
            else "a device or a socket"
        )
        raise ResultsFileError(f"{path}: is {what}, not a regular file: a results file is an HDF5 file")
    return st.st_size


class CheckedFile:
    """An open results file and the bytes its reads may still allocate."""

    def __init__(self, path, f: h5py.File, size: int):
        self.path, self.f = path, f
        self.capacity = DEFLATE_MAX_RATIO * size
        self.left = self.capacity
        self.size = size

    def fail(self, obj, msg: str) -> NoReturn:
        name = obj if isinstance(obj, str) else obj.name
        raise ResultsFileError(f"{self.path}: {name}: {msg}")

    def _charge(self, obj, nbytes: int) -> None:
        if nbytes > self.left:
            self.fail(
                obj,
                f"declares {_size(nbytes)} of data, more than a file of {_size(self.size)} can hold "
                f"(at most {DEFLATE_MAX_RATIO} x its size, {_size(self.capacity)}, over the whole file)",
            )
        self.left -= nbytes

    def _get(self, parent: h5py.Group, name: str, kind: type):
        """The object ``name`` of ``parent``: there, in the file, of ``kind``."""
        link = parent.get(name, getlink=True)
        if link is None:
            self.fail(f"{parent.name.rstrip('/')}/{name}", "missing")
        if not isinstance(link, h5py.HardLink):
            self.fail(f"{parent.name.rstrip('/')}/{name}", f"is a {type(link).__name__}, not an object of the file")
        obj = parent[name]
        if not isinstance(obj, kind):
            self.fail(obj, f"is a {type(obj).__name__}, expected a {kind.__name__}")
        if isinstance(obj, h5py.Dataset) and (obj.is_virtual or obj.external):
            self.fail(obj, "keeps its data outside the file (virtual or external storage)")
        return obj

    def group(self, parent: h5py.Group, name: str) -> h5py.Group:
        return self._get(parent, name, h5py.Group)

    def has(self, parent: h5py.Group, name: str) -> bool:
        """Whether ``parent`` has a link ``name`` (of any kind: :meth:`group` and :meth:`array` check it)."""
        return parent.get(name, getlink=True) is not None

    def array(
        self,
        parent: h5py.Group,
        name: str,
        kinds: str,
        rows: int | None = None,
        cols: int | None = None,
        finite: bool = False,
    ):
        """Dataset ``name`` as an array: numbers of the numpy ``kinds``, 1-D of ``rows`` values,
        or (with ``cols``) ``rows`` x ``cols`` (a flat dataset of that size is reshaped);
        ``finite``: no NaN or infinity among them."""
        d = self._get(parent, name, h5py.Dataset)
        if d.dtype.kind not in kinds or d.dtype.names is not None:
            self.fail(d, f"has dtype {d.dtype}, expected {'integers' if kinds == INTEGER else 'numbers'}")
        if cols is None:
            if d.ndim != 1 or (rows is not None and d.shape[0] != rows):
                self.fail(d, f"has shape {d.shape}, expected ({'n' if rows is None else rows},)")
        elif rows is None or d.size != rows * cols:
            self.fail(d, f"has shape {d.shape}, expected ({rows}, {cols})")
        self._charge(d, d.size * d.dtype.itemsize)
        out = np.asarray(d[()])
        if finite and not np.all(np.isfinite(out)):
            self.fail(d, "holds a value that is not a finite number")
        return out if cols is None else out.reshape(-1, cols)

    def strings(self, parent: h5py.Group, name: str, rows: int) -> np.ndarray:
        """Dataset ``name``: ``rows`` strings (object array of str), read a block at a time."""
        d = self._get(parent, name, h5py.Dataset)
        if h5py.check_string_dtype(d.dtype) is None:
            self.fail(d, f"has dtype {d.dtype}, expected strings")
        if d.shape != (rows,):
            self.fail(d, f"has shape {d.shape}, expected ({rows},)")
        self._charge(d, rows * d.dtype.itemsize)
        out = np.empty(rows, dtype=object)
        text = d.asstr(errors="replace")
        for a in range(0, rows, STRING_BLOCK):
            block = text[a : a + STRING_BLOCK]
            self._charge(d, sum(len(s) for s in block))
            out[a : a + len(block)] = block
        return out

    def text(self, parent: h5py.Group, name: str) -> str:
        """Dataset ``name``: one string."""
        d = self._get(parent, name, h5py.Dataset)
        if h5py.check_string_dtype(d.dtype) is None or d.shape != ():
            self.fail(d, f"is {d.dtype} of shape {d.shape}, expected one string")
        value = d.asstr(errors="replace")[()]
        self._charge(d, len(value))
        return value

    def attrs(self, obj) -> dict:
        """The scalar attributes of ``obj`` (numbers as Python numbers, text as str); an
        attribute of another shape or kind is not one of the format's and is left out."""
        out = {}
        for name in obj.attrs:
            a = obj.attrs.get_id(name)
            if a.shape != () or (a.dtype.kind not in REAL and h5py.check_string_dtype(a.dtype) is None):
                continue
            v = obj.attrs[name]
            if isinstance(v, bytes):
                v = v.decode(errors="replace")
            self._charge(obj, len(v) if isinstance(v, str) else a.dtype.itemsize)
            out[name] = v.item() if isinstance(v, np.generic) else v
        return out

    def number(self, obj, attrs: dict, name: str, bound: Bound) -> float:
        """The attribute ``name`` (from ``attrs``, :meth:`attrs` of ``obj``): a number within ``bound``."""
        v = attrs.get(name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not bound.contains(v):
            self.fail(obj, f"attribute {name} = {v!r}: must be a number {bound.text()}")
        return float(v)


@contextlib.contextmanager
def checked_file(path) -> Iterator[CheckedFile]:
    """Open the results file ``path`` for reading; h5py's errors on it (a damaged file, a
    filter it lacks) become :class:`ResultsFileError` naming the file."""
    path = os.fspath(path)
    size = regular_file(path)
    try:
        with h5py.File(path, "r") as f:
            yield CheckedFile(path, f, size)
    except ResultsFileError:
        raise
    except (OSError, RuntimeError, KeyError, TypeError, ValueError) as exc:
        raise ResultsFileError(f"{path}: cannot be read as a results file (HDF5: {exc})") from None

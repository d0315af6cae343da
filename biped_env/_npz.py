"""Reading ``.npz`` archives (and checking ``.mat`` files) with every size capped before
it is read.

``numpy.load`` believes an archive: a member's header may declare an array of any size (a
``MemoryError``, or a long wait), and a small compressed member may inflate to gigabytes
(a zip bomb), which it decompresses whole before anything can be checked. :func:`read_npz`
reads the same archives (those of ``numpy.savez`` and ``numpy.savez_compressed``) and
checks, in this order, before it reads any array's data:

1. the archive's directory: at most :data:`MAX_MEMBERS` members, each an ``.npy`` named
   once, their declared uncompressed sizes summing to at most ``max_bytes``
   (:data:`MAX_BYTES` by default);
2. each member's ``.npy`` header: a plain dtype (numbers, bools or strings; no objects,
   so no pickle is ever run) and a shape whose size in bytes fits the member's declared
   size exactly;

and then reads exactly that many bytes (the zip layer checks each member's CRC). Anything
else raises ``ValueError`` saying what is wrong (the caller adds the file's name).
"""

from __future__ import annotations

import math
import os
import zipfile
import zlib
from typing import Any

import numpy as np

#: Most uncompressed bytes read from one archive (1 GiB).
MAX_BYTES = 2**30
#: Most members (arrays) in one archive.
MAX_MEMBERS = 100_000
#: Largest ``.npy`` header read (bytes).
MAX_HEADER = 10_000

_NPY_MAGIC = b"\x93NUMPY"
_READ_ERRORS = (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, zlib.error,
                NotImplementedError, RuntimeError, KeyError, ValueError, TypeError,
                SyntaxError, OverflowError, UnicodeDecodeError)


def _read_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    with zf.open(info) as f:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(f, max_header_size=MAX_HEADER)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(f, max_header_size=MAX_HEADER)
        else:
            raise ValueError(f"unknown .npy format version {version}")
        if dtype.hasobject or dtype.fields is not None or dtype.kind not in "biufcSU":
            raise ValueError(f"array of dtype {dtype} (only plain numbers, bools and strings "
                             f"are read)")
        count = math.prod(shape)
        nbytes = count * dtype.itemsize
        header_bytes = f.tell()
        if header_bytes + nbytes != info.file_size:
            raise ValueError(f"its header declares an array of {nbytes} bytes {shape}, but the "
                             f"member holds {info.file_size - header_bytes}")
        data = f.read(nbytes)
        if len(data) != nbytes or f.read(1):  # reading to the end checks the CRC
            raise ValueError("member shorter or longer than declared")
    a = np.frombuffer(data, dtype=dtype, count=count) if count else np.empty(0, dtype)
    return a.reshape(shape, order="F" if fortran else "C").copy()


def read_npz(path: str | os.PathLike, max_bytes: int = MAX_BYTES) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` archive at ``path``, by name, sizes checked first (see
    the module docstring); ``ValueError`` for a damaged, oversized or foreign file."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(_NPY_MAGIC))
            fh.seek(0)
            if head == _NPY_MAGIC:
                raise ValueError("holds a single array (.npy), not an .npz archive of fields")
            if not head:
                raise ValueError("the file is empty")
            with zipfile.ZipFile(fh) as zf:
                infos = zf.infolist()
                if len(infos) > MAX_MEMBERS:
                    raise ValueError(f"{len(infos)} members; at most {MAX_MEMBERS} are read")
                total = sum(i.file_size for i in infos)
                if total > max_bytes:
                    raise ValueError(f"its members declare {total} bytes uncompressed; at most "
                                     f"{max_bytes} are read")
                out: dict[str, Any] = {}
                for info in infos:
                    if not info.filename.endswith(".npy"):
                        raise ValueError(f"member {info.filename!r} is not an .npy array")
                    name = info.filename[:-4]
                    if name in out:
                        raise ValueError(f"member {info.filename!r} appears twice")
                    try:
                        out[name] = _read_member(zf, info)
                    except _READ_ERRORS as exc:
                        raise ValueError(f"member {info.filename!r}: {exc}") from None
                return out
    except ValueError:
        raise
    except _READ_ERRORS as exc:
        raise ValueError(f"{type(exc).__name__}: {exc}") from None


def check_mat(path: str | os.PathLike, max_bytes: int = MAX_BYTES) -> None:
    """Check a Matlab 5 ``.mat`` file's sizes before ``scipy.io.loadmat`` reads it: its
    top-level elements, compressed ones inflated in a stream and counted, may hold at most
    ``max_bytes`` in all; ``ValueError`` otherwise (scipy inflates each compressed element
    whole, so a small file could otherwise take gigabytes). Files that are not Matlab 5
    (v4, v7.3) are left to scipy."""
    try:
        with open(path, "rb") as fh:
            header = fh.read(128)
            if len(header) < 128 or not header.startswith(b"MATLAB 5.0"):
                return
            endian = {b"IM": "<", b"MI": ">"}.get(header[126:128])
            if endian is None:
                return
            total = 0
            while True:
                tag = fh.read(8)
                if len(tag) < 8:
                    return
                dtype, nbytes = np.frombuffer(tag, dtype=f"{endian}u4")
                if dtype >> 16:  # a small element: its data is in the tag
                    continue
                if dtype != 15:  # not compressed: its size is what it says
                    total += int(nbytes)
                    if total > max_bytes:
                        raise ValueError(f"its elements hold more than {max_bytes} bytes")
                    fh.seek(int(nbytes), os.SEEK_CUR)
                    continue
                inflate = zlib.decompressobj()
                left = int(nbytes)
                while left > 0:
                    chunk = fh.read(min(left, 2**20))
                    if not chunk:
                        break
                    left -= len(chunk)
                    data = chunk
                    while data:
                        out = inflate.decompress(data, 2**24)
                        total += len(out)
                        if total > max_bytes:
                            raise ValueError(f"its compressed elements inflate to more than "
                                             f"{max_bytes} bytes")
                        data = inflate.unconsumed_tail
                    if inflate.eof:
                        break
                fh.seek(left, os.SEEK_CUR)
    except ValueError:
        raise
    except (OSError, zlib.error, EOFError):
        return  # damaged: scipy says what is wrong


__all__ = ["read_npz", "check_mat", "MAX_BYTES", "MAX_MEMBERS"]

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
import tokenize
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
                SyntaxError, OverflowError, UnicodeDecodeError,
                tokenize.TokenError)   # numpy parses a damaged .npy header with tokenize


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


#: Matlab 5 data types (mi*): item sizes of the numeric ones.
_MI_SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 9: 8, 12: 8, 13: 8, 16: 1, 17: 2, 18: 4}
_MI_MATRIX, _MI_COMPRESSED = 14, 15
#: Matlab 5 array classes (mx*) read: cell, struct, object, char, sparse, numeric.
_MX_CELL, _MX_STRUCT, _MX_OBJECT, _MX_CHAR, _MX_SPARSE = 1, 2, 3, 4, 5
_MX_NUMERIC = set(range(6, 16))


class _Elements:
    """Reads the data elements of a Matlab 5 buffer, each checked to fit."""

    def __init__(self, buf: bytes, endian: str):
        self.buf, self.pos, self.endian = buf, 0, endian

    def next(self) -> tuple[int, bytes]:
        buf, pos = self.buf, self.pos
        if pos + 8 > len(buf):
            if pos + 4 <= len(buf):
                first = int(np.frombuffer(buf, f"{self.endian}u4", 1, pos)[0])
                if first >> 16:
                    return self._small(first)
            raise ValueError("an element runs past the end of its parent")
        first, nbytes = (int(v) for v in np.frombuffer(buf, f"{self.endian}u4", 2, pos))
        if first >> 16:  # small element: 2-byte type, 2-byte size, 4 bytes of data in the tag
            return self._small(first)
        end = pos + 8 + nbytes
        if end > len(buf):
            raise ValueError(f"an element of {nbytes} bytes runs past the end of its parent")
        self.pos = end + (-nbytes) % 8 if first != _MI_COMPRESSED else end
        return first, buf[pos + 8:end]

    def _small(self, first: int) -> tuple[int, bytes]:
        nbytes, dtype = first >> 16, first & 0xFFFF
        if nbytes > 4:
            raise ValueError("a small element holds more than 4 bytes")
        data = self.buf[self.pos + 4:self.pos + 4 + nbytes]
        self.pos += 8
        return dtype, data

    def done(self) -> bool:
        return self.pos >= len(self.buf)


def _ints(endian: str, dtype: int, data: bytes, what: str) -> np.ndarray:
    if dtype not in (5, 6) or len(data) % 4:  # miINT32 / miUINT32
        raise ValueError(f"{what}: not 32-bit integers (type {dtype}, {len(data)} bytes)")
    return np.frombuffer(data, f"{endian}{'i4' if dtype == 5 else 'u4'}").astype(np.int64)


def _check_matrix(data: bytes, endian: str, depth: int = 0) -> None:
    """An miMATRIX element's contents are consistent: flags, dimensions, name, and data
    whose sizes match the dimensions; cells and structs checked recursively."""
    if not data:
        return  # an empty matrix
    if depth > 32:
        raise ValueError("structs or cells nested deeper than 32")
    el = _Elements(data, endian)
    flags = _ints(endian, *el.next(), "array flags")
    if flags.size != 2:
        raise ValueError("bad array flags")
    mx, complex_ = int(flags[0]) & 0xFF, bool(int(flags[0]) & 0x800)
    dims = _ints(endian, *el.next(), "dimensions")
    if dims.size < 2 or (dims < 0).any():
        raise ValueError(f"bad dimensions {dims.tolist()}")
    count = math.prod(int(d) for d in dims)
    if count * 8 > MAX_BYTES:
        raise ValueError(f"dimensions {dims.tolist()} exceed the size cap")
    name_type, _ = el.next()
    if name_type not in (1, 2):
        raise ValueError("bad array name")
    if mx in _MX_NUMERIC or mx == _MX_CHAR:
        for _ in range(2 if complex_ else 1):
            dtype, part = el.next()
            size = _MI_SIZES.get(dtype)
            if size is None:
                raise ValueError(f"array data of unknown type {dtype}")
            if mx != _MX_CHAR and len(part) != count * size:
                raise ValueError(f"array data of {len(part)} bytes for dimensions {dims.tolist()}")
        return
    if mx in (_MX_STRUCT, _MX_OBJECT):
        if mx == _MX_OBJECT:
            el.next()  # the class name
        length = _ints(endian, *el.next(), "field name length")
        names_type, names = el.next()
        if length.size != 1 or length[0] <= 0 or names_type not in (1, 2) or len(names) % int(length[0]):
            raise ValueError("bad struct field names")
        count *= len(names) // int(length[0])
    elif mx == _MX_SPARSE:
        if dims.size != 2:
            raise ValueError(f"a sparse matrix of dimensions {dims.tolist()}")
        rows = _ints(endian, *el.next(), "sparse row indices")
        cols = _ints(endian, *el.next(), "sparse column starts")
        if cols.size != int(dims[1]) + 1 or cols[0] != 0 or (np.diff(cols) < 0).any() \
                or cols[-1] > rows.size or (rows < 0).any() or (rows >= max(int(dims[0]), 1)).any():
            raise ValueError("a sparse matrix's indices do not match its dimensions")
        for _ in range(2 if complex_ else 1):
            dtype, part = el.next()
            size = _MI_SIZES.get(dtype)
            if size is None or len(part) < int(cols[-1]) * size:
                raise ValueError("a sparse matrix's values do not match its indices")
        return
    elif mx != _MX_CELL:
        raise ValueError(f"array class {mx} (a function handle or an opaque object) is not read")
    for _ in range(count):
        dtype, part = el.next()
        if dtype != _MI_MATRIX:
            raise ValueError(f"a cell or field of type {dtype}, not a matrix")
        _check_matrix(part, endian, depth + 1)


def _inflate(data: bytes, max_bytes: int) -> bytes:
    inflate = zlib.decompressobj()
    out = inflate.decompress(data, max_bytes + 1)
    if len(out) > max_bytes:
        raise ValueError(f"its compressed elements inflate to more than {max_bytes} bytes")
    if not inflate.eof or inflate.unconsumed_tail or inflate.unused_data:
        raise ValueError("a compressed element is damaged (truncated or corrupted)")
    return out


def check_mat(path: str | os.PathLike, max_bytes: int = MAX_BYTES) -> None:
    """Check a Matlab 5 ``.mat`` file before ``scipy.io.loadmat`` reads it; ``ValueError``
    saying what is wrong. scipy trusts a file: it inflates each compressed element whole
    (a small file could take gigabytes) and may crash the process on a damaged one. So:

    - every top-level element is a matrix or a compressed one and fits in the file;
    - compressed elements inflate (one at a time, at most ``max_bytes`` in all) to one
      whole matrix, the zlib checksum intact;
    - every matrix is consistent (flags, dimensions, name, data sizes matching the
      dimensions, a sparse matrix's indices, cells and structs recursively); function
      handles and opaque objects are refused (the project never writes them).

    Files that are not Matlab 5 (v4, v7.3) are left to scipy."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read(max_bytes + 129)
    except OSError:
        return  # the loader's own open says what is wrong
    if len(raw) > max_bytes + 128:
        raise ValueError(f"larger than {max_bytes} bytes")
    if len(raw) < 128 or not raw.startswith(b"MATLAB 5.0"):
        return
    endian = {b"IM": "<", b"MI": ">"}.get(raw[126:128])
    if endian is None:
        return
    el = _Elements(raw[128:], endian)
    total = 0
    while not el.done():
        dtype, data = el.next()
        if dtype == _MI_COMPRESSED:
            try:
                data = _inflate(data, max_bytes - total)
            except zlib.error as exc:
                raise ValueError(f"a compressed element is damaged ({exc})") from None
            inner = _Elements(data, endian)
            dtype, matrix = inner.next()
            if dtype != _MI_MATRIX or not inner.done():
                raise ValueError("a compressed element does not hold one matrix")
            data = matrix
        elif dtype != _MI_MATRIX:
            raise ValueError(f"a top-level element of type {dtype}, not a matrix")
        total += len(data)
        if total > max_bytes:
            raise ValueError(f"its elements hold more than {max_bytes} bytes")
        _check_matrix(data, endian)


__all__ = ["read_npz", "check_mat", "MAX_BYTES", "MAX_MEMBERS"]

"""The safe .npz reader: a damaged .npy header is a ValueError naming the member."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest

from biped_env.util.npz import read_npz


def _archive(tmp_path, member: bytes):
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        z.writestr("a.npy", member)
    path = tmp_path / "damaged.npz"
    path.write_bytes(out.getvalue())
    return path


@pytest.mark.parametrize("old,new", [
    (b"'shape': (3,), }", b"'shape': ((3,), }"),   # an unclosed bracket: numpy's tokenizer fails
    (b"'shape': (3,), }", b"'shape': (3,, }"),     # not Python: a syntax error
    (b"'descr': '<i8'", b"'descr': '<i8"),        # an unclosed string
])
def test_a_damaged_header_is_a_value_error(tmp_path, old, new):
    buf = io.BytesIO()
    np.savez(buf, a=np.arange(3))
    good = zipfile.ZipFile(io.BytesIO(buf.getvalue())).read("a.npy")
    assert old in good
    with pytest.raises(ValueError, match="member 'a.npy'"):
        read_npz(_archive(tmp_path, good.replace(old, new)))

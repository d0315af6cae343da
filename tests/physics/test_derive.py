"""The generated equations of motion are what the committed derivation script makes."""

from __future__ import annotations

import difflib
import re
from pathlib import Path

import pytest

import biped_env


@pytest.mark.slow
def test_generated_file_is_up_to_date():
    from biped_env.physics import derive

    committed = (Path(biped_env.__file__).parent / "physics" / "generated.py").read_text()
    regenerated = derive.generate()
    # The header names the sympy version that made the file; another version that makes
    # the same code is no difference.
    committed, regenerated = (re.sub(r"\(sympy [^)]*\)", "(sympy)", t, count=1)
                              for t in (committed, regenerated))
    if regenerated != committed:
        diff = "".join(list(difflib.unified_diff(
            committed.splitlines(keepends=True), regenerated.splitlines(keepends=True),
            "committed generated.py", "derive.generate()"))[:60])
        pytest.fail("biped_env/physics/generated.py differs from what `python -m biped_env.physics.derive` "
                    f"makes now; regenerate it and commit:\n{diff}")


def test_generated_header_names_its_orders():
    from biped_env.physics import generated as _generated
    from biped_env.physics import derive

    doc = _generated.__doc__
    assert "python -m biped_env.physics.derive" in doc
    assert "[" + ", ".join(derive.COORDINATES) + "]" in doc
    assert "[" + ", ".join(derive.CONSTANTS) + "]" in doc

"""docs/TOOL.md's quick tour, run as written: the taught model walks the 60 s."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: Tour commands that open a window; they are drawn to a file instead.
WINDOWS = {"gui", "view"}


def tour_commands() -> list[list[str]]:
    """The commands of the "Quick tour" block of docs/TOOL.md, comments dropped."""
    text = (ROOT / "docs" / "TOOL.md").read_text()
    block = text.split("## Quick tour", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    return [shlex.split(line.split("#", 1)[0]) for line in block.strip().splitlines()
            if line.split("#", 1)[0].strip()]


def test_the_tour_block_is_found():
    cmds = tour_commands()
    assert cmds[0][0] == "biped-sim" and all(c[0] == "biped-sim" for c in cmds)
    assert ["biped-sim", "teach", "pd100.npz", "--out", "mymodel.npz"] in cmds


@pytest.mark.slow
def test_the_tour_walks_as_written(tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    outputs = []
    for cmd in tour_commands():
        args = cmd[1:]
        if args[0] in WINDOWS:
            args = [*args, "--snapshot", f"{args[0]}.png"]
        if args[0] in ("simulate", "demo", "video"):
            args.append("--no-progress")
        proc = subprocess.run([sys.executable, "-m", "biped_env.tool.cli", *args], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, f"{' '.join(cmd)}:\n{proc.stdout}\n{proc.stderr}"
        assert "Traceback" not in proc.stderr
        outputs.append(proc.stdout)
    last = tour_commands()[-1]
    assert last[:3] == ["biped-sim", "simulate", "--controller"] and last[3] == "mymodel.npz"
    seconds = last[last.index("--seconds") + 1]
    assert seconds == "60"
    assert "done: simulated 60.00 s of 60 s" in outputs[-1], outputs[-1]

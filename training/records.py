"""A run's record: the evaluation curve (``curve.csv``, ``curve.png``), VecMonitor's
``monitor.csv``, and the machine, package versions and source digests of ``run.json``."""

from __future__ import annotations

import csv
import os
import platform
import subprocess
from pathlib import Path
from typing import Any
from collections.abc import Mapping

import numpy as np
from biped_env.util.atomic import atomic_savefig, atomic_write_bytes

CURVE_FIELDS = ("timesteps", "mean_reward", "std_reward", "mean_ep_length", "min_ep_length",
                "mean_distance_m", "wall_s")


def write_curve_row(path: str, row: Mapping[str, Any]) -> None:
    """Add ``row`` to the curve file, rewriting it atomically (a kill never leaves half a row)."""
    import io
    old = Path(path).read_bytes() if os.path.exists(path) else b""
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=CURVE_FIELDS)
    if not old:
        w.writeheader()
    w.writerow(row)
    atomic_write_bytes(path, old + buf.getvalue().encode())


def read_curve(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """``curve.csv`` -> dict of columns (float arrays)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in CURVE_FIELDS}


def read_monitor(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """VecMonitor's ``monitor.csv`` -> ``steps`` (env steps at each episode's end, all envs
    together), ``r`` (episode return), ``l`` (length)."""
    with open(path, newline="") as fh:
        first = fh.readline()
        if not first.startswith("#"):
            fh.seek(0)
        rows = list(csv.DictReader(fh))
    r = np.array([float(x["r"]) for x in rows])
    length = np.array([float(x["l"]) for x in rows])
    return {"steps": np.cumsum(length), "r": r, "l": length}


def plot_curve(curve_csv: str | os.PathLike, out_png: str | os.PathLike, title: str = "",
               monitor_csv: str | os.PathLike | None = None) -> None:
    """Plot the training curve: training episode return (running mean of 100 episodes, from
    ``monitor_csv`` if given), evaluation return (+- std), episode length, distance walked."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = read_curve(curve_csv)
    panels = 4 if monitor_csv is not None and os.path.exists(monitor_csv) else 3
    fig, axes = plt.subplots(1, panels, figsize=(4 * panels, 3.4))
    if panels == 4:
        m = read_monitor(monitor_csv)
        k = min(100, max(len(m["r"]), 1))
        smooth = np.convolve(m["r"], np.ones(k) / k, mode="valid") if len(m["r"]) >= k else m["r"]
        axes[0].plot(m["steps"], m["r"], ",", color="0.6", alpha=0.5)
        axes[0].plot(m["steps"][len(m["steps"]) - len(smooth):], smooth, color="C0")
        axes[0].set_ylabel("training episode return (10 s)")
        axes = axes[1:]
    t = c["timesteps"]
    axes[0].plot(t, c["mean_reward"], "o-", ms=3)
    axes[0].fill_between(t, c["mean_reward"] - c["std_reward"], c["mean_reward"] + c["std_reward"], alpha=0.25)
    axes[0].set_ylabel("evaluation return (20 s)")
    axes[1].plot(t, c["mean_ep_length"], "o-", ms=3, label="mean")
    axes[1].plot(t, c["min_ep_length"], ".-", ms=3, label="min")
    axes[1].set_ylabel("evaluation episode length (10 ms steps)", fontsize=9)
    axes[1].legend(fontsize=8)
    axes[2].plot(t, c["mean_distance_m"], "o-", ms=3)
    axes[2].set_ylabel("evaluation distance walked (m)")
    for ax in fig.axes:
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    atomic_savefig(fig, out_png, dpi=90)
    plt.close(fig)


def machine_info() -> dict[str, Any]:
    """Python, platform, CPU and package versions, for the run record."""
    import importlib.metadata as md

    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = {}
    for pkg in ("biped-env", "numpy", "scipy", "numba", "gymnasium", "stable-baselines3", "torch", "PyYAML"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                timeout=10).stdout.strip() or None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "biped_env",
                                "baselines", "training"], cwd=root, capture_output=True, text=True,
                               timeout=10).stdout.split("\n")
        dirty = [line[3:] for line in dirty if line.strip()]
    except (OSError, subprocess.SubprocessError):
        commit, dirty = None, None
    return {"python": platform.python_version(), "platform": platform.platform(), "cpu": cpu,
            "cpu_count": os.cpu_count(), "git_commit": commit, "git_modified": dirty,
            "source_sha256": source_digest(root), "versions": versions}


def source_digest(root: Path) -> dict[str, str]:
    """SHA-256 of the Python sources of biped_env, baselines and training (the code a run
    depends on, committed or not): equal digests mean the same simulator and scripts."""
    import hashlib

    out = {}
    for pkg in ("biped_env", "baselines", "training"):
        h = hashlib.sha256()
        for f in sorted((root / pkg).rglob("*.py")):  # the subpackages too (physics, envs, cr, ...)
            h.update(f.relative_to(root / pkg).as_posix().encode() + b"\0" + f.read_bytes())
        out[pkg] = h.hexdigest()[:16]
    return out


def _plain(obj: Any) -> Any:
    """Config values as plain YAML types (tuples -> lists)."""
    if isinstance(obj, Mapping):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj

"""Optional dependencies: which extra of ``pyproject.toml`` installs each, and the error a
user meets without it.

The core (numpy, scipy, gymnasium, numba) simulates; drawing, video, training and the
tests need extras. A command that needs one calls :func:`require` before it does any work,
and every entry point runs through :func:`run_main`, which turns a missing optional module
into one line, ``PROG: error: WHAT needs MODULE, in the EXTRA extra: pip install
"biped-env[EXTRA]"``, and exit status 2 instead of a traceback.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any
from collections.abc import Callable, Sequence

#: Importable top-level module -> (the package pip installs, the extra that has it).
EXTRAS = {
    "PIL": ("Pillow", "render"),
    "matplotlib": ("matplotlib", "render"),
    "imageio": ("imageio", "render"),
    "imageio_ffmpeg": ("imageio-ffmpeg", "render"),
    "moviepy": ("moviepy", "render"),
    "yaml": ("PyYAML", "train"),
    "stable_baselines3": ("stable-baselines3", "train"),
    "torch": ("torch", "train"),
    "tensorboard": ("tensorboard", "train"),
    "tqdm": ("tqdm", "train"),
    "rich": ("rich", "train"),
    "mujoco": ("mujoco", "bench"),
    "sympy": ("sympy", "dev"),
    "pytest": ("pytest", "dev"),
}


class MissingExtra(ImportError):
    """An optional module is not installed; the message says which extra installs it."""

    def __init__(self, module: str, what: str):
        top = module.split(".")[0]
        package, extra = EXTRAS.get(top, (top, None))
        self.module, self.extra = top, extra
        if extra is None:
            text = f"{what} needs {package}: pip install {package}"
        else:
            text = f'{what} needs {package}, in the {extra} extra: pip install "biped-env[{extra}]"'
        super().__init__(text, name=top)


def install_line(extra: str) -> str:
    """``pip install "biped-env[EXTRA]"``."""
    return f'pip install "biped-env[{extra}]"'


def require(module: str, what: str) -> Any:
    """Import ``module`` or raise :class:`MissingExtra` saying that ``what`` needs it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if exc.name is not None and exc.name.split(".")[0] not in EXTRAS:
            raise  # a broken install of something else: not ours to explain
        raise MissingExtra(module, what) from None


def as_missing_extra(exc: BaseException, what: str) -> MissingExtra | None:
    """``exc`` as a :class:`MissingExtra` where it is a missing optional module, else None."""
    if isinstance(exc, MissingExtra):
        return exc
    if isinstance(exc, ImportError) and exc.name and exc.name.split(".")[0] in EXTRAS:
        return MissingExtra(exc.name, what)
    return None


def progress_bar(total: int, enabled: bool, unit: str, desc: str) -> Any:
    """A tqdm progress bar of ``total`` ``unit``s (shown where stderr is a terminal), or
    None where not ``enabled`` or tqdm (an optional module) is not installed."""
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, unit=unit, desc=desc, disable=None, leave=False)


def run_main(prog: str, main: Callable[[Sequence[str] | None], Any],
             argv: Sequence[str] | None = None, what: str | None = None) -> int:
    """Run an entry point's ``main(argv)``; a missing optional module ends it with
    ``PROG: error: ...`` on stderr and exit status 2. Returns the exit status."""
    try:
        status = main(argv)
    except ImportError as exc:
        missing = as_missing_extra(exc, what or prog)
        if missing is None:
            raise
        print(f"{prog}: error: {missing}", file=sys.stderr)
        return 2
    return int(status or 0)


__all__ = ["EXTRAS", "MissingExtra", "require", "run_main", "as_missing_extra", "install_line", "progress_bar"]

"""The layers' arrows point one way: util <- physics <- envs <- tool, and biped_env never
imports the controllers or training (it finds them through entry points)."""

from __future__ import annotations

import ast
from pathlib import Path

import biped_env

ROOT = Path(biped_env.__file__).parent
#: package -> the biped_env packages its modules may import
ALLOWED = {
    "util": {"util"},
    "physics": {"util", "physics"},
    "envs": {"util", "physics", "envs"},
    "tool": {"util", "physics", "envs", "tool"},
}


def _imports(path: Path, root: Path = ROOT) -> list[tuple[int, str]]:
    """(line, dotted module) of every import in ``path``, relative ones made absolute."""
    parts = ("biped_env", *path.relative_to(root).with_suffix("").parts)
    package = parts if path.name == "__init__.py" else parts[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join([*package[:len(package) - node.level + 1], *([base] if base else [])])
            out += [(node.lineno, base)] + [(node.lineno, f"{base}.{a.name}") for a in node.names]
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module":
            if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                out.append((node.lineno, node.args[0].value))
    return out


def violations(root: Path) -> list[str]:
    bad = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        layer = rel.parts[0] if len(rel.parts) > 1 else None
        for line, mod in _imports(path, root):
            top = mod.split(".")[0]
            if top in ("baselines", "training"):
                bad.append(f"{rel}:{line} imports {mod}")
            if top == "biped_env" and layer is not None and mod.count(".") >= 1:
                target = mod.split(".")[1]
                if target in ALLOWED and target not in ALLOWED[layer]:
                    bad.append(f"{rel}:{line} ({layer}) imports {mod}")
    return bad


def test_every_import_points_down_the_layers():
    bad = violations(ROOT)
    assert not bad, "\n".join(bad)


def test_the_check_sees_a_wrong_arrow(tmp_path):
    (tmp_path / "physics").mkdir()
    (tmp_path / "physics" / "probe.py").write_text(
        "from biped_env.envs import env\nfrom ..tool import cli\nimport importlib\n"
        "importlib.import_module('baselines.pd')\n")
    (tmp_path / "envs").mkdir()
    (tmp_path / "envs" / "fine.py").write_text("from biped_env.physics import dynamics\nfrom . import rules\n")
    found = violations(tmp_path)
    assert {f.split(" imports ")[1] for f in found} >= {"biped_env.envs.env", "biped_env.tool.cli",
                                                        "baselines.pd"}
    assert all(f.startswith("physics/probe.py:") for f in found), found

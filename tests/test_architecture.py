"""The folder layout is the architecture: each wing imports only the wings below it.

sketch → model → rewards → rl → creativity → studio, the CLI on top; ``errors``,
``fileio``, ``folders``, ``limits``, ``seeding``, ``device``, ``precision`` are leaves every
wing may use.
Function-local imports are for heavy optional dependencies only, never to dodge a cycle,
so this checks every import statement, at any depth, and the line budget of each module.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "vinci_cli"
LEAVES = {"errors", "fileio", "folders", "limits", "seeding", "device", "precision",
          "_register", "__init__"}
RANK = {"sketch": 1, "model": 2, "rewards": 3, "rl": 4, "creativity": 5, "studio": 6, "cli": 7,
        "__main__": 8}
MAX_LINES = 700


def _wing(module: str) -> str:
    """``vinci_cli.rl.env`` → ``rl``; a leaf module → its own name."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _rank(wing: str) -> int:
    return 0 if wing in LEAVES else RANK[wing]


def _modules() -> list[Path]:
    return sorted(p for p in PKG.rglob("*.py") if "assets" not in p.parts)


def _is_module(name: str) -> bool:
    return (PKG / f"{name}.py").is_file() or (PKG / name / "__init__.py").is_file()


def _imports(path: Path) -> list[tuple[int, str]]:
    rel = path.relative_to(PKG.parent).with_suffix("")
    package = ".".join(rel.parts[:-1])
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1]
                                + ([base] if base else []))
            if base == "vinci_cli":  # from vinci_cli import fileio → the leaf itself
                out += [(node.lineno, f"vinci_cli.{a.name}" if _is_module(a.name)
                         else "vinci_cli") for a in node.names]
            else:
                out.append((node.lineno, base))
    return [(n, m) for n, m in out if m == "vinci_cli" or m.startswith("vinci_cli.")]


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PKG)))
def test_imports_flow_one_way(path: Path) -> None:
    rel = path.relative_to(PKG.parent).with_suffix("")
    here = _wing(".".join(rel.parts))
    bad = [f"line {n}: {m}" for n, m in _imports(path)
           if m != "vinci_cli" and _rank(_wing(m)) > _rank(here)
           and not (here in LEAVES and _wing(m) in LEAVES)]
    assert not bad, f"{path.relative_to(PKG)} ({here}) imports from a higher wing: {bad}"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PKG)))
def test_modules_stay_small(path: Path) -> None:
    n = len(path.read_text(encoding="utf-8").splitlines())
    assert n <= MAX_LINES, f"{path.relative_to(PKG)} has {n} lines (split it by concept)"


def test_every_wing_is_known() -> None:
    wings = {p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert wings <= set(RANK) - {"__main__"}, f"unknown wing(s): {sorted(wings - set(RANK))}"


def _local_imports(path: Path) -> list[str]:
    """``vinci_cli`` imports inside functions (allowed in cli/ only, to keep start-up fast)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            for sub in ast.walk(node):
                if isinstance(sub, ast.ImportFrom) and (sub.module or "").startswith("vinci_cli"):
                    out.append(f"line {sub.lineno}: {sub.module}")
    return out


@pytest.mark.parametrize("path", [p for p in _modules() if p.relative_to(PKG).parts[0] != "cli"],
                         ids=lambda p: str(p.relative_to(PKG)))
def test_engine_imports_its_own_modules_at_the_top(path: Path) -> None:
    bad = _local_imports(path)
    assert not bad, f"{path.relative_to(PKG)} imports Vinci modules inside functions: {bad}"

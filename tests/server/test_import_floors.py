"""Imports point down only (DESIGN section 3): a rule within `server.eval`, by reading the source.

The layers between packages are checked by `lint-imports` (import-linter, contracts in
`pyproject.toml`); this one is finer than a layer. Every `import` counts, including those
inside functions and under `TYPE_CHECKING`.
"""

from __future__ import annotations

import ast
from pathlib import Path

SERVER = Path(__file__).resolve().parents[2] / "server"


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found


def offenders(package: str, forbidden: str, *, allow: tuple[str, ...] = ()) -> list[str]:
    out = []
    for path in sorted((SERVER / package).rglob("*.py")):
        if path.name in allow:
            continue
        bad = sorted(
            m for m in imported_modules(path) if m == forbidden or m.startswith(forbidden + ".")
        )
        if bad:
            out.append(f"{path.relative_to(SERVER.parent)}: {', '.join(bad)}")
    return out


def test_only_the_eval_command_imports_the_pipeline() -> None:
    """The analyses return `report.Section`s; `pipeline` puts them together."""
    assert offenders("eval", "server.eval.pipeline", allow=("pipeline.py",)) == []
    users = [
        str(p.relative_to(SERVER))
        for p in sorted(SERVER.rglob("*.py"))
        if p.name != "pipeline.py" and "server.eval.pipeline" in imported_modules(p)
    ]
    assert users == ["commands/eval.py"]

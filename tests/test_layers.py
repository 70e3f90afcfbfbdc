"""The layers: the core package imports no cell implementation and no app."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUTSIDE = ("sim", "real", "worker", "backend", "cli", "bench")
# A "module:name" string is an import by another name (registries, entry points).
DOTTED = re.compile(rf"^({'|'.join(OUTSIDE)})(\.[A-Za-z_]+)*(:[A-Za-z_]+)?$")


def imports_of(path: Path) -> list[tuple[int, str]]:
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and DOTTED.match(node.value) and ("." in node.value or ":" in node.value):
            found.append((node.lineno, node.value))
    return found


def test_the_core_imports_no_cell_and_no_app() -> None:
    bad = [f"{path.relative_to(ROOT)}:{line}: {name}"
           for path in sorted((ROOT / "flatcell").rglob("*.py"))
           for line, name in imports_of(path) if name.split(".")[0].split(":")[0] in OUTSIDE]
    assert not bad, "the core reaches outside itself:\n" + "\n".join(bad)


def test_the_check_sees_every_kind_of_import(tmp_path: Path) -> None:
    probe = tmp_path / "probe.py"
    probe.write_text("import sim.cell\nfrom worker import runner\n"
                     "def f():\n    from backend.main import create_app\n"
                     "REG = {'x': 'bench.sim_speed:run'}\nOK = 'simple words'\n")
    assert [name for _, name in imports_of(probe)] == [
        "sim.cell", "worker", "backend.main", "bench.sim_speed:run"]

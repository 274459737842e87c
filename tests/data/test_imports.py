"""The modules of voxbench.data import one another in one direction only (no circle, not even through an import
inside a function)."""

import ast
from pathlib import Path

import voxbench.data

DATA = Path(voxbench.data.__file__).parent


def _imports(path: Path) -> set[str]:
    """The voxbench.data modules a file imports anywhere in it (module level or inside functions)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module == "voxbench.data":
            out.update(alias.name for alias in node.names if (DATA / f"{alias.name}.py").is_file())
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("voxbench.data."):
            out.add(node.module.split(".")[2])
    return out - {path.stem}


def test_the_data_modules_import_without_a_circle():
    graph = {p.stem: _imports(p) for p in DATA.glob("*.py") if p.stem != "__init__"}
    assert graph["torch_dataset"] >= {"errors"} and "reader" not in graph["torch_dataset"]
    assert "reader" not in graph["hashing"] and "hashing" in graph["reader"]
    done, path = set(), []

    def visit(module):
        assert module not in path, f"import circle: {' -> '.join(path[path.index(module) :] + [module])}"
        if module in done:
            return
        path.append(module)
        for dep in sorted(graph[module]):
            visit(dep)
        path.pop()
        done.add(module)

    for module in sorted(graph):
        visit(module)

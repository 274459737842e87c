"""The imports of voxbench/ go one way (docs/design.md, "Layers: who may import whom"): no module imports from a
layer below its own, and no chain of imports, counting those inside functions, comes back to where it started."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "voxbench"


def _layers() -> list[tuple[str, list[str]]]:
    """(layer, module names) of the design doc's table, top (imported by all) first."""
    text = (ROOT / "docs" / "design.md").read_text()
    section = text.split("## Layers: who may import whom", 1)[1]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[0] not in ("layer", "---"):
            rows.append((cells[0], re.findall(r"`([\w.]+)`", cells[1])))
    assert rows, "docs/design.md has no layer table"
    return rows


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(name: str, path: Path, modules: dict) -> set[str]:
    """The voxbench modules ``name`` imports anywhere in its file (a package's submodule imported by name counts as
    that submodule, not the package)."""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1] + ([node.module] if node.module else []))
            subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules]
            targets = subs + ([base] if len(subs) < len(node.names) else [])
        for t in targets:
            while t not in modules and "." in t:
                t = t.rsplit(".", 1)[0]
            if t in modules and t != name and t.startswith("voxbench"):
                found.add(t)
    return found


def _layer_of(name: str, layers) -> int:
    best, index = "", None
    for i, (_, names) in enumerate(layers):
        for prefix in names:
            if (name == prefix or name.startswith(prefix + ".")) and len(prefix) > len(best):
                best, index = prefix, i
    assert index is not None, f"{name} is in no layer of docs/design.md's table"
    return index


def _graph():
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def test_every_module_is_in_a_layer_and_imports_only_its_own_or_those_above():
    layers = _layers()
    wrong = []
    for name, targets in _graph().items():
        mine = _layer_of(name, layers)
        for t in sorted(targets):
            if _layer_of(t, layers) > mine:
                wrong.append(f"{name} ({layers[mine][0]}) imports {t} ({layers[_layer_of(t, layers)][0]})")
    assert not wrong, "imports that climb back up:\n" + "\n".join(wrong)


def test_no_chain_of_imports_comes_back():
    graph = _graph()
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not cycles, f"modules that import each other (through a chain): {cycles}"


def test_the_checker_sees_a_cycle_and_a_climb(tmp_path):
    # the parser on a file written here: a function-level import counts, relative imports resolve
    pkg = tmp_path / "voxbench"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "a.py").write_text("def f():\n    from voxbench.cli import main\n    from . import b\n")
    (pkg / "sub" / "b.py").write_text("from voxbench.sub.a import f\n")
    modules = {"voxbench": pkg / "__init__.py", "voxbench.sub": pkg / "sub" / "__init__.py"}
    modules.update({f"voxbench.sub.{m}": pkg / "sub" / f"{m}.py" for m in "ab"})
    modules["voxbench.cli"] = pkg / "cli.py"
    assert _imports("voxbench.sub.a", modules["voxbench.sub.a"], modules) == {"voxbench.cli", "voxbench.sub.b"}
    assert _imports("voxbench.sub.b", modules["voxbench.sub.b"], modules) == {"voxbench.sub.a"}
    layers = _layers()
    assert _layer_of("voxbench.cli", layers) == len(layers) - 1 and _layer_of("voxbench.data.kitti", layers) == 1


MAX_MODULE_LINES = 600  # docs/design.md, "Layers": a module longer than this holds more than one concern


def test_no_module_is_longer_than_the_design_allows():
    long = {
        name: n for name, path in _modules().items() if (n := len(path.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert not long, f"modules over {MAX_MODULE_LINES} lines (split them by concern): {long}"

"""The direction of imports, docs/ARCHITECTURE.md section 2's layer table (read from there), held to the code:
no circle, no arrow upwards.

Every module of ``pipeline`` and ``probes`` is parsed with ``ast``; its imports are all of them, those at the
top and those inside functions (a lazy import runs as surely as one at the top, only later), so no test
depends on what another has imported before.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("pipeline", "probes")

ARCHITECTURE = ROOT / "docs" / "ARCHITECTURE.md"


def documented_layers(text: str) -> dict[str, tuple[tuple[str, ...], tuple[str, ...]]]:
    """ARCHITECTURE section 2's layer table (between its ``<!-- layers -->`` marks), from the bottom up: each
    layer, the module prefixes it holds, and the layers it may import besides its own. A module belongs to the
    layer of its longest matching prefix."""
    start, end = text.index("<!-- layers -->"), text.index("<!-- /layers -->")
    rows = [line for line in text[start:end].splitlines() if line.startswith("| ")][1:]  # past the header
    layers = {}
    for row in rows:
        layer, modules, deps = (cell.strip() for cell in row.strip("|").split("|"))
        prefixes = tuple(m.strip().strip("`") for m in modules.split(","))
        layers[layer] = (prefixes, () if deps == "nothing" else tuple(d.strip() for d in deps.split(",")))
    return layers


LAYERS = documented_layers(ARCHITECTURE.read_text())

# Importing the package registers the envs: pipeline/__init__.py imports pipeline.envs and nothing else.
PACKAGE_LAYER = {"pipeline": "envs", "probes": "probes"}

# Arrows upwards that ARCHITECTURE section 2 names as exceptions: none now (the checkpoint loader the actors
# import sits below them). An exception would be (importer, imported) here and in that section.
UPWARDS: set[tuple[str, str]] = set()

STORE_QUESTIONS = {"STORE_ROOT", "dataset_root", "covered_seed_indices"}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for package in PACKAGES for p in sorted((ROOT / package).rglob("*.py"))}


def imported_from(node: ast.ImportFrom, name: str, is_package: bool) -> str:
    """The absolute module an ``from ... import`` reads from (relative imports resolved)."""
    if not node.level:
        return node.module or ""
    base = name.split(".") if is_package else name.split(".")[:-1]
    base = base[: len(base) - node.level + 1]
    return ".".join([*base, *([node.module] if node.module else [])])


def imports(name: str, path: Path, known: dict[str, Path]) -> Iterator[tuple[str, int, list[str]]]:
    """(module imported, line, names taken from it) for every import in the file, lazy ones included. A name
    that is itself a module (``from pipeline.store import manifest``) counts as an import of that module.
    Imports under ``if TYPE_CHECKING:`` run only in a type checker, never, so they are not imports here."""
    tree = ast.parse(path.read_text(), filename=str(path))
    type_only = {
        id(inner)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and ast.unparse(node.test).endswith("TYPE_CHECKING")
        for inner in ast.walk(node)
    }
    for node in ast.walk(tree):
        if id(node) in type_only:
            continue
        if isinstance(node, ast.Import):
            targets = [(alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = imported_from(node, name, path.name == "__init__.py")
            targets = [
                (f"{base}.{a.name}", []) if f"{base}.{a.name}" in known else (base, [a.name]) for a in node.names
            ]
        else:
            continue
        for target, names in targets:
            while target not in known and "." in target:
                target = target.rsplit(".", 1)[0]
            if target in known and target != name:
                yield target, node.lineno, names


def import_graph(known: dict[str, Path]) -> dict[str, dict[str, int]]:
    """module -> {module it imports: first line}."""
    graph: dict[str, dict[str, int]] = {}
    for name, path in known.items():
        edges = graph.setdefault(name, {})
        for target, line, _ in imports(name, path, known):
            edges.setdefault(target, line)
    return graph


def layer_of(module: str) -> str:
    if module in PACKAGE_LAYER:
        return PACKAGE_LAYER[module]
    matches = [
        (len(prefix), layer)
        for layer, (prefixes, _) in LAYERS.items()
        for prefix in prefixes
        if module == prefix or module.startswith(prefix + ".")
    ]
    if not matches:
        raise AssertionError(f"{module} is in no layer of LAYERS: add it where ARCHITECTURE section 2 puts it")
    return max(matches)[1]


def cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each a circle of imports."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return found


@pytest.fixture(scope="module")
def known() -> dict[str, Path]:
    return modules()


def test_no_module_imports_itself_through_others(known):
    circles = cycles(import_graph(known))
    assert not circles, "import circles (move what both sides need below them): " + "; ".join(
        " <-> ".join(c) for c in circles
    )


def test_each_layer_may_import_only_layers_below_it():
    """LAYERS runs from the bottom up, as ARCHITECTURE section 2's list does, so the direction has no circle."""
    order = list(LAYERS)
    wrong = [
        f"{layer} -> {d}" for i, (layer, (_, deps)) in enumerate(LAYERS.items()) for d in deps if d not in order[:i]
    ]
    assert not wrong, "layers allowed to import a layer at or above their own: " + ", ".join(wrong)


def test_every_import_follows_the_documented_direction(known):
    wrong = []
    for name, edges in import_graph(known).items():
        layer = layer_of(name)
        allowed = {layer, *LAYERS[layer][1]}
        for target, line in edges.items():
            if layer_of(target) not in allowed and (name, target) not in UPWARDS:
                wrong.append(f"{known[name].relative_to(ROOT)}:{line} ({layer}) imports {target} ({layer_of(target)})")
    assert not wrong, "imports against docs/ARCHITECTURE.md section 2:\n" + "\n".join(wrong)


def test_the_documented_upward_arrow_is_still_there(known):
    """An exception nobody needs any more should go, so the table says what the code does."""
    graph = import_graph(known)
    assert all(target in graph[name] for name, target in UPWARDS)


def test_store_questions_are_asked_of_the_store(known):
    """Where datasets live and which seed indices a dataset covers are the store's answers, not the actors'."""
    import pipeline.store

    assert set(pipeline.store.__all__) >= STORE_QUESTIONS
    elsewhere = [
        f"{known[name].relative_to(ROOT)}:{line} takes {sorted(STORE_QUESTIONS & set(names))} from {target}"
        for name, path in known.items()
        for target, line, names in imports(name, path, known)
        if STORE_QUESTIONS & set(names) and not target.startswith("pipeline.store")
    ]
    assert not elsewhere, "\n".join(elsewhere)


def test_a_circle_is_found_where_one_is_added(known, tmp_path):
    """The checkpoint policy taking PolicyOutput from the actors again would close a circle with the actors'
    lazy import of the checkpoint loader: the graph must see it."""
    path = known["pipeline.checkpoints.policy"]
    edited = tmp_path / "policy.py"
    edited.write_text(path.read_text() + "\n\ndef _again():\n    from pipeline.actors.policies import PolicyOutput\n")
    graph = import_graph({**known, "pipeline.checkpoints.policy": edited})
    assert ["pipeline.actors.policies", "pipeline.checkpoints.policy"] in cycles(graph)


def test_the_layer_table_is_read_from_the_architecture_doc():
    """The test's table is the doc's: a layer added to the doc is one the test holds the code to."""
    assert list(LAYERS)[:3] == ["leaves", "policy", "envs"] and LAYERS["leaves"][1] == ()
    assert LAYERS["training"][0] == ("pipeline.training",) and "actors" in LAYERS["training"][1]
    edited = ARCHITECTURE.read_text().replace("| metrics | `pipeline.metrics` | leaves, envs, store |",
                                              "| metrics | `pipeline.metrics` | leaves, envs |")  # fmt: skip
    assert documented_layers(edited)["metrics"][1] == ("leaves", "envs")

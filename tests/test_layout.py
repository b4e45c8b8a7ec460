"""The layout's import rule, read from the import graph of every module (imports inside functions
included, so a function-level import cannot hide a cycle):

- drake_grasp.core imports neither system package;
- drake_grasp.niryo and drake_grasp.visuomotor never import each other;
- no module imports itself back through others (no import cycle between modules).
The command line (drake_grasp.cli) sits on top and may import anything.
"""

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "drake_grasp"
SYSTEMS = ("niryo", "visuomotor")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def import_graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in PKG.rglob("*.py")}
    graph = {m: set() for m in modules}
    for mod, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                # "from drake_grasp.core import scene" imports the module drake_grasp.core.scene
                names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules else node.module
                         for a in node.names]
            else:
                continue
            for n in names:
                while n and n not in modules:
                    n = n.rpartition(".")[0]
                if n and n.startswith("drake_grasp") and n != mod and n != "drake_grasp":
                    graph[mod].add(n)
    return graph


def layer(mod: str) -> str | None:
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else None


def test_core_and_systems_import_one_way():
    bad = []
    for mod, deps in import_graph().items():
        own = layer(mod)
        for d in deps:
            other = layer(d)
            if own == "core" and other in SYSTEMS + ("cli",):
                bad.append(f"{mod} imports {d}")
            if own in SYSTEMS and other in SYSTEMS and other != own:
                bad.append(f"{mod} imports {d}")
            if own in SYSTEMS and other == "cli":
                bad.append(f"{mod} imports {d}")
    assert not bad, "imports against the layout rule:\n" + "\n".join(sorted(bad))


def test_no_import_cycles():
    graph = import_graph()
    cycles, state = [], {}

    def visit(m, stack):
        state[m] = "open"
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == "open":
                cycles.append(" -> ".join(stack[stack.index(d):] + [d]))
            elif d not in state:
                visit(d, stack)
        stack.pop()
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [])
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def test_the_rule_catches_a_violation(tmp_path, monkeypatch):
    # the checker itself: a core module importing a system is reported
    fake = tmp_path / "drake_grasp"
    (fake / "core").mkdir(parents=True)
    (fake / "niryo").mkdir()
    (fake / "__init__.py").write_text("")
    (fake / "core" / "__init__.py").write_text("")
    (fake / "niryo" / "__init__.py").write_text("")
    (fake / "niryo" / "planner.py").write_text("from drake_grasp.core import bad\n")
    (fake / "core" / "bad.py").write_text("def f():\n    from drake_grasp.niryo.planner import X\n")
    monkeypatch.setattr(__import__(__name__), "PKG", fake)
    graph = import_graph()
    assert graph["drake_grasp.core.bad"] == {"drake_grasp.niryo.planner"}
    try:
        test_core_and_systems_import_one_way()
    except AssertionError as e:
        assert "drake_grasp.core.bad imports drake_grasp.niryo.planner" in str(e)
    else:
        raise AssertionError("the violation was not reported")
    try:
        test_no_import_cycles()
    except AssertionError as e:
        assert "drake_grasp.core.bad -> drake_grasp.niryo.planner -> drake_grasp.core.bad" in str(e)
    else:
        raise AssertionError("the cycle was not reported")

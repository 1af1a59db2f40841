"""Import direction of the layers (issue 8), read from the source with ast, never by importing it.

The layers, bottom to top; a module may import only from its own layer or below:

==================  =====  ===========================================================
package             layer  what
==================  =====  ===========================================================
fish_msgs_py        0      the contract: topics, QoS, field layouts, conversions, errors
fish_plant          1      exact plant, FishParams, fin, agent model, disturbances
fish_observer       2      the observer numerics (peer of fish_controller)
fish_controller     2      the controller numerics (peer of fish_observer)
fish_system         3      scenarios, assembly, pure closed loop, bags, metrics, analysis
fish_nodes          4      the rclpy nodes, the only package that imports the ROS stack
launch_scripts      5      command lines and the orchestrator (may import ROS lazily)
==================  =====  ===========================================================

Rules checked on every module under ``src/`` and ``launch_scripts/``, each failure naming the
file, the line, the module and the import statement:

- ``upward``: an import of a higher layer (also inside a function or ``if TYPE_CHECKING:``);
- ``peer``: fish_observer and fish_controller importing each other;
- ``cycle``: a cycle of any length in the module-level import graph (Tarjan's strongly
  connected components, one cycle printed per component); ``if TYPE_CHECKING:`` imports are
  not executed and so are not edges;
- ``hidden``: a project import inside a function or method (or through ``importlib``)
  outside launch_scripts, where the module-level graph above cannot see it;
- ``ros``: rclpy or a ROS message/interface package imported outside fish_nodes and
  launch_scripts;
- ``unlayered``: a package under ``src/`` that has no place in the table above.

A self-test runs the checker on a small synthetic tree in ``tmp_path`` with one violation of
each kind, so the checks on the real tree cannot pass vacuously.
"""

from __future__ import annotations

import ast
import dataclasses
from collections.abc import Iterator
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[2]

LAYERS: dict[str, int] = {
    "fish_msgs_py": 0,
    "fish_plant": 1,
    "fish_observer": 2,
    "fish_controller": 2,
    "fish_system": 3,
    "fish_nodes": 4,
    "launch_scripts": 5,
}
PEERS = frozenset({"fish_observer", "fish_controller"})
ROS_ALLOWED = frozenset({"fish_nodes", "launch_scripts"})
LAZY_ALLOWED = frozenset({"launch_scripts"})  # the ROS stack is an optional extra there
ROS_PACKAGES = frozenset(
    {
        "rclpy",
        "geometry_msgs",
        "rosgraph_msgs",
        "std_srvs",
        "std_msgs",
        "sensor_msgs",
        "diagnostic_msgs",
        "rcl_interfaces",
        "nav_msgs",
        "builtin_interfaces",
    }
)
RULES = ("upward", "peer", "cycle", "hidden", "ros", "unlayered")


def is_ros(top: str) -> bool:
    """Whether a top-level package name belongs to the ROS stack (rclpy wheels, interfaces)."""
    if top in LAYERS:
        return False
    return (
        top in ROS_PACKAGES
        or top == "rcl"
        or top.startswith(("rclpy", "rcl_", "rosidl"))
        or top.endswith(("_msgs", "_srvs", "_interfaces"))
    )


@dataclasses.dataclass(frozen=True)
class Import:
    """One imported module of one import statement."""

    module: str  # the importing module, dotted
    path: Path
    line: int
    text: str  # the statement as written (unparsed)
    target: str  # the imported module, absolute and dotted (a known module where possible)
    lazy: bool  # inside a function or method, or through importlib
    type_only: bool  # inside ``if TYPE_CHECKING:``

    @property
    def where(self) -> str:
        """``path:line``, the path relative to the repository where it lies inside it."""
        return f"{_shown(self.path)}:{self.line}"


@dataclasses.dataclass(frozen=True)
class Violation:
    """One broken rule, printable as ``path:line: module: `import`: why``."""

    rule: str
    module: str
    line: int
    text: str
    detail: str
    path: Path

    def __str__(self) -> str:
        where = f"{_shown(self.path)}:{self.line}"
        return f"[{self.rule}] {where}: {self.module}: `{self.text}`: {self.detail}"


def _shown(path: Path) -> Path:
    return path.relative_to(REPO) if path.is_relative_to(REPO) else path


def discover(src: Path, scripts: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every package under ``src`` and the scripts package."""
    modules: dict[str, Path] = {}
    roots = [p for p in sorted(src.iterdir()) if (p / "__init__.py").is_file()]
    roots.append(scripts)
    for root in roots:
        for path in sorted(root.rglob("*.py")):
            parts = [root.name, *path.relative_to(root).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
    return modules


def _is_type_checking(test: ast.expr) -> bool:
    if isinstance(test, ast.Name):
        return test.id == "TYPE_CHECKING"
    return isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"


def _import_nodes(
    node: ast.AST, lazy: bool, type_only: bool
) -> Iterator[tuple[ast.Import | ast.ImportFrom | ast.Call, bool, bool]]:
    """Every import statement (and literal ``importlib.import_module`` call) with its context."""
    if isinstance(node, (ast.Import, ast.ImportFrom)):
        yield node, lazy, type_only
        return
    if isinstance(node, ast.If) and _is_type_checking(node.test):
        for stmt in node.body:
            yield from _import_nodes(stmt, lazy, True)
        for stmt in node.orelse:
            yield from _import_nodes(stmt, lazy, type_only)
        return
    if isinstance(node, ast.Call) and _dynamic_import_name(node) is not None:
        yield node, True, type_only  # hidden from the module-level graph wherever it sits
    inner = lazy or isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
    for child in ast.iter_child_nodes(node):
        yield from _import_nodes(child, inner, type_only)


def _dynamic_import_name(call: ast.Call) -> str | None:
    func = call.func
    name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
    if name not in ("import_module", "__import__") or not call.args:
        return None
    arg = call.args[0]
    return arg.value if isinstance(arg, ast.Constant) and isinstance(arg.value, str) else None


def _known(name: str, modules: dict[str, Path]) -> str:
    """The longest known module that ``name`` is or lies inside (``name`` itself if none)."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        candidate = ".".join(parts[:n])
        if candidate in modules:
            return candidate
    return name


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> list[Import]:
    """Every import of one module, resolved to absolute dotted targets."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_package = path.name == "__init__.py"
    found: list[Import] = []
    for node, lazy, type_only in _import_nodes(tree, False, False):
        text = ast.unparse(node)
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [_known(alias.name, modules) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                base = node.module or ""
            else:
                package = module.split(".") if is_package else module.split(".")[:-1]
                package = package[: len(package) - (node.level - 1)]
                base = ".".join([*package, *([node.module] if node.module else [])])
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                targets.append(sub if sub in modules else _known(base, modules))
        else:
            name = _dynamic_import_name(node)
            assert name is not None
            targets = [_known(name, modules)]
        for target in dict.fromkeys(targets):
            found.append(Import(module, path, node.lineno, text, target, lazy, type_only))
    return found


def strongly_connected(graph: dict[str, dict[str, Import]]) -> list[list[str]]:
    """Tarjan's strongly connected components of ``graph`` (iterative, so no recursion limit)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work: list[tuple[str, Iterator[str]]] = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, successors = work[-1]
            for succ in successors:
                if succ not in index:
                    index[succ] = low[succ] = len(index)
                    stack.append(succ)
                    on_stack.add(succ)
                    work.append((succ, iter(sorted(graph[succ]))))
                    break
                if succ in on_stack:
                    low[node] = min(low[node], index[succ])
            else:
                work.pop()
                if work:
                    parent = work[-1][0]
                    low[parent] = min(low[parent], low[node])
                if low[node] == index[node]:
                    component: list[str] = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    components.append(sorted(component))
    return components


def cycle_in(component: list[str], graph: dict[str, dict[str, Import]]) -> list[str]:
    """One shortest cycle through the first module of a strongly connected component."""
    start = component[0]
    members = set(component)
    previous: dict[str, str] = {}
    frontier = [start]
    while frontier:
        following: list[str] = []
        for node in frontier:
            for succ in sorted(graph[node]):
                if succ == start:
                    path = [node]
                    while path[-1] != start:
                        path.append(previous[path[-1]])
                    return [start, *reversed(path[:-1]), start]
                if succ in members and succ not in previous:
                    previous[succ] = node
                    following.append(succ)
        frontier = following
    raise AssertionError(f"no cycle through {start} in {component}")  # not strongly connected


def check_tree(src: Path, scripts: Path) -> list[Violation]:
    """Every violation of the layering in the packages under ``src`` and ``scripts``."""
    modules = discover(src, scripts)
    violations: list[Violation] = []
    graph: dict[str, dict[str, Import]] = {m: {} for m in modules}
    for module, path in modules.items():
        top = module.split(".")[0]
        if top not in LAYERS:
            violations.append(
                Violation("unlayered", module, 1, "", "package has no layer in LAYERS", path)
            )
            continue
        for imp in imports_of(module, path, modules):
            target_top = imp.target.split(".")[0]

            def flag(rule: str, detail: str, imp: Import = imp) -> None:
                violations.append(
                    Violation(rule, imp.module, imp.line, imp.text, detail, imp.path)
                )

            if is_ros(target_top) and top not in ROS_ALLOWED:
                flag("ros", f"imports {target_top} outside {sorted(ROS_ALLOWED)}")
            if target_top not in LAYERS:
                continue  # third party or standard library
            if LAYERS[target_top] > LAYERS[top]:
                flag(
                    "upward",
                    f"{top} (layer {LAYERS[top]}) imports {imp.target} "
                    f"(layer {LAYERS[target_top]})",
                )
            if top in PEERS and target_top in PEERS and target_top != top:
                flag("peer", f"peer numerics packages: {top} imports {imp.target}")
            if imp.lazy and top not in LAZY_ALLOWED:
                flag("hidden", f"project import of {imp.target} inside a function")
            if not imp.lazy and not imp.type_only and imp.target in modules:
                graph[module].setdefault(imp.target, imp)
    for component in strongly_connected(graph):
        if len(component) == 1 and component[0] not in graph[component[0]]:
            continue
        cycle = cycle_in(component, graph)
        first = graph[cycle[0]][cycle[1]]
        steps = " -> ".join(
            f"{a} (line {graph[a][b].line}: `{graph[a][b].text}`)"
            for a, b in zip(cycle[:-1], cycle[1:], strict=True)
        )
        violations.append(
            Violation(
                "cycle",
                first.module,
                first.line,
                first.text,
                f"import cycle {steps} -> {cycle[-1]}",
                first.path,
            )
        )
    return violations


# --- the real tree ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def real_violations() -> list[Violation]:
    return check_tree(REPO / "src", REPO / "launch_scripts")


def test_every_layer_is_scanned() -> None:
    modules = discover(REPO / "src", REPO / "launch_scripts")
    assert {m.split(".")[0] for m in modules} == set(LAYERS)
    assert len(modules) > 50, sorted(modules)
    edges = sum(len(imports_of(m, p, modules)) for m, p in modules.items())
    assert edges > 200, edges


@pytest.mark.parametrize("rule", RULES)
def test_layering(rule: str, real_violations: list[Violation]) -> None:
    broken = [str(v) for v in real_violations if v.rule == rule]
    if broken:
        pytest.fail(f"{len(broken)} {rule} violation(s):\n" + "\n".join(broken), pytrace=False)


def test_unit_tier_imports_no_ros() -> None:
    """tests/unit runs without rclpy: no ROS import there, nor below its module-level imports."""
    modules = discover(REPO / "src", REPO / "launch_scripts")
    ros_at_import: dict[str, str] = {}  # module -> the first ROS-bound import it runs on import
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for module, path in modules.items():
        for imp in imports_of(module, path, modules):
            if imp.lazy or imp.type_only:
                continue
            top = imp.target.split(".")[0]
            if is_ros(top) or top == "fish_nodes":
                ros_at_import.setdefault(module, f"{imp.where}: `{imp.text}`")
            if imp.target in modules:
                graph[module].add(imp.target)
    broken: list[str] = []
    for test_file in sorted((REPO / "tests" / "unit").rglob("*.py")):
        name = "tests.unit." + test_file.stem
        for imp in imports_of(name, test_file, modules):
            top = imp.target.split(".")[0]
            if is_ros(top) or top == "fish_nodes":
                broken.append(f"{imp.where}: `{imp.text}`")
                continue
            seen: set[str] = set()
            todo = [imp.target] if imp.target in modules else []
            while todo:
                current = todo.pop()
                if current in seen:
                    continue
                seen.add(current)
                if current in ros_at_import:
                    broken.append(
                        f"{imp.where}: `{imp.text}` reaches {current}: {ros_at_import[current]}"
                    )
                    break
                todo.extend(graph[current])
    if broken:
        pytest.fail("the unit tier imports the ROS stack:\n" + "\n".join(broken), pytrace=False)


# --- self-test on a synthetic tree ----------------------------------------------------------
SYNTHETIC = {
    "src/fish_msgs_py/__init__.py": "from __future__ import annotations\n",
    "src/fish_msgs_py/errors.py": "class FishError(ValueError):\n    pass\n",
    "src/fish_msgs_py/topics.py": (  # upward, line 2
        "from fish_msgs_py.errors import FishError\nfrom fish_plant.params import FishParams\n"
    ),
    "src/fish_plant/__init__.py": "",
    "src/fish_plant/params.py": "import math\n\nfrom fish_msgs_py import errors\n",
    # a cycle of three through a relative import: a -> b -> c -> a
    "src/fish_plant/a.py": "from fish_plant import b\n",
    "src/fish_plant/b.py": "from . import c\n",
    "src/fish_plant/c.py": "import fish_plant.a\n",
    # a hidden (lazy) project import, downward but invisible to the module-level graph
    "src/fish_plant/d.py": (
        "import numpy\n\n\nclass D:\n    def f(self):\n"
        "        import matplotlib\n        from fish_msgs_py.errors import FishError\n"
    ),
    "src/fish_observer/__init__.py": "",
    "src/fish_observer/ndo.py": "from fish_controller.asmc import Smc\n",  # peer, line 1
    "src/fish_controller/__init__.py": "",
    # a type-only cycle is no cycle
    "src/fish_controller/asmc.py": (
        "from __future__ import annotations\n\nfrom typing import TYPE_CHECKING\n\n"
        "if TYPE_CHECKING:\n    from fish_controller.guidance import G\n"
    ),
    "src/fish_controller/guidance.py": "from fish_controller import asmc\n",
    "src/fish_system/__init__.py": "",
    "src/fish_system/x.py": (  # ros at line 1 and, lazily, line 6; hidden importlib at line 7
        "import rclpy\nimport importlib\n\n\ndef f():\n    from geometry_msgs.msg import Pose\n"
        "    return importlib.import_module('fish_plant.a')\n"
    ),
    "src/fish_nodes/__init__.py": "import rclpy\nfrom std_srvs.srv import Trigger\n",
    "src/fish_extra/__init__.py": "",  # unlayered
    "launch_scripts/__init__.py": "",
    "launch_scripts/run.py": (
        "from fish_system import x\n\n\ndef main():\n    import rclpy\n"
        "    from fish_nodes import base\n"
    ),
}


def test_checker_detects_each_kind(tmp_path: Path) -> None:
    for rel, source in SYNTHETIC.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(source)
    violations = check_tree(tmp_path / "src", tmp_path / "launch_scripts")
    found = {(v.rule, v.module, v.line) for v in violations}
    assert found == {
        ("upward", "fish_msgs_py.topics", 2),
        ("cycle", "fish_plant.a", 1),
        ("hidden", "fish_plant.d", 7),
        ("peer", "fish_observer.ndo", 1),
        ("ros", "fish_system.x", 1),
        ("ros", "fish_system.x", 6),
        ("hidden", "fish_system.x", 7),
        ("unlayered", "fish_extra", 1),
    }, "\n".join(map(str, violations))
    (cycle,) = [v for v in violations if v.rule == "cycle"]
    assert "fish_plant.a (line 1" in cycle.detail
    assert "fish_plant.b (line 1: `from . import c`)" in cycle.detail
    assert "fish_plant.c (line 1: `import fish_plant.a`) -> fish_plant.a" in cycle.detail
    (upward,) = [v for v in violations if v.rule == "upward"]
    assert str(upward).endswith(
        "fish_msgs_py.topics: `from fish_plant.params import FishParams`: "
        "fish_msgs_py (layer 0) imports fish_plant.params (layer 1)"
    )


def test_tarjan_finds_long_and_self_cycles() -> None:
    imp = Import("m", Path("m.py"), 1, "", "", False, False)
    ring = {f"m{i}": {f"m{(i + 1) % 7}": imp} for i in range(7)}
    graph = {**ring, "x": {"x": imp}, "y": {"m0": imp}, "z": {}}
    components = strongly_connected(graph)
    assert sorted(components) == [[f"m{i}" for i in range(7)], ["x"], ["y"], ["z"]]
    assert cycle_in(components[[c[0] for c in components].index("m0")], graph) == [
        *[f"m{i}" for i in range(7)],
        "m0",
    ]
    assert cycle_in(["x"], graph) == ["x", "x"]

"""Static import structure of a package, read with :mod:`ast` (the package is never imported).

Used by ``scripts/arch_report.py`` (the report) and ``test/test_architecture.py`` (the rules).

What counts:

* every ``import`` / ``from ... import`` inside the package, at module level or inside a function,
  becomes an edge ``importer -> imported module``.  ``from pkg.mod import name`` points at the
  module ``pkg.mod.name`` when that is a module, else at ``pkg.mod``.  Imports under
  ``if TYPE_CHECKING:`` are kept for the privacy rule but left out of the cycle graph (they never
  run).  Dynamic imports (``importlib.import_module``) are not seen.
* a *private use* is a single-underscore name imported from, or read as an attribute of, another
  module of the package; or a private module (``dsp/_kernels.py``) imported from outside the
  package folder that holds it.
* a module cycle is a strongly connected component of more than one module, or a module that
  imports itself; a subpackage cycle is the same on the graph whose nodes are the subpackages
  (``radar_repr_ros.dsp``, ...), each top-level module being a node of its own.
* a *foreign import* (:func:`foreign_imports`, the layer rules) is an import of an outside
  module that a file's folder may not use, e.g. rclpy (:func:`is_ros_module`) outside
  ``nodes/``; this one also sees ``importlib.import_module("...")`` with a literal name.
"""

from __future__ import annotations

import ast
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

PACKAGE = "radar_repr_ros"


@dataclass(frozen=True)
class Edge:
    """One import statement (or one name of it) from ``source`` to the module ``target``."""

    source: str
    target: str
    path: str
    line: int
    type_checking: bool
    function_level: bool


@dataclass(frozen=True)
class PrivateUse:
    """``source`` (file ``path``, line ``line``) uses ``target.name``, private to ``target``;
    ``name`` is None when the module ``target`` itself is private to another folder."""

    source: str
    target: str
    name: str | None
    path: str
    line: int
    kind: str  # "import", "attribute" or "private module"

    def __str__(self) -> str:
        what = f"{self.target}.{self.name}" if self.name else self.target
        return f"{self.path}:{self.line}: {self.source} -> {what} ({self.kind})"


@dataclass(frozen=True)
class Function:
    qualname: str
    path: str
    line: int
    lines: int


@dataclass
class ModuleInfo:
    name: str
    path: str  # relative to the checkout root, posix
    is_package: bool
    lines: int

    @property
    def context(self) -> str:
        """The package that relative imports of this module start from."""
        return self.name if self.is_package else self.name.rpartition(".")[0]


@dataclass
class Analysis:
    root: Path
    package: str
    modules: dict[str, ModuleInfo] = field(default_factory=dict)
    edges: list[Edge] = field(default_factory=list)
    private_uses: list[PrivateUse] = field(default_factory=list)
    functions: list[Function] = field(default_factory=list)

    def path_of(self, module: str) -> str:
        return self.modules[module].path


def is_private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def subpackage_of(module: str) -> str:
    """``radar_repr_ros.dsp.cfar`` -> ``radar_repr_ros.dsp``; top-level modules are their own."""
    return ".".join(module.split(".")[:2])


def _module_name(rel: Path) -> tuple[str, bool]:
    parts = list(rel.with_suffix("").parts)
    if parts[-1] == "__init__":
        return ".".join(parts[:-1]), True
    return ".".join(parts), False


def _is_type_checking(test: ast.expr) -> bool:
    if isinstance(test, ast.Name):
        return test.id == "TYPE_CHECKING"
    return isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"


class _FileScanner:
    """Collects the imports, private uses and functions of one module."""

    def __init__(self, analysis: Analysis, module: ModuleInfo) -> None:
        self.a = analysis
        self.m = module
        self.bindings: dict[str, str] = {}  # local name -> module of the package it names

    # -- resolution -----------------------------------------------------------------------------
    def _absolute(self, module: str | None, level: int) -> str | None:
        if level == 0:
            return module
        base = self.m.context.split(".")
        if level - 1 > len(base) - 1:
            return None
        base = base[: len(base) - (level - 1)]
        return ".".join(base + ([module] if module else []))

    def _inside(self, module: str) -> bool:
        return module == self.a.package or module.startswith(self.a.package + ".")

    def _known_prefix(self, dotted: str) -> str | None:
        parts = dotted.split(".")
        for n in range(len(parts), 0, -1):
            candidate = ".".join(parts[:n])
            if candidate in self.a.modules:
                return candidate
        return None

    # -- records --------------------------------------------------------------------------------
    def _edge(self, target: str, node: ast.Import | ast.ImportFrom, tc: bool, fn: bool) -> None:
        edge = Edge(self.m.name, target, self.m.path, node.lineno, tc, fn)
        if edge not in self.a.edges[-len(node.names) :]:  # one edge per statement and module
            self.a.edges.append(edge)

    def _private(self, target: str, name: str | None, line: int, kind: str) -> None:
        self.a.private_uses.append(PrivateUse(self.m.name, target, name, self.m.path, line, kind))

    def _check_private_module(self, target: str, line: int) -> None:
        """A module under a private name (``pkg.sub._mod``) may be imported only from inside
        ``pkg.sub``."""
        parts = target.split(".")
        for i in range(len(parts) - 1, 0, -1):
            if is_private(parts[i]):
                owner = ".".join(parts[:i])
                ctx = self.m.context
                if not (ctx == owner or ctx.startswith(owner + ".")):
                    self._private(target, None, line, "private module")
                return

    # -- walk -----------------------------------------------------------------------------------
    def scan(self, tree: ast.Module) -> None:
        self._walk(tree.body, tc=False, fn=False, prefix="")
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and is_private(node.attr):
                owner = self._resolve_expr(node.value)
                if owner is None or owner == self.m.name:
                    continue
                sub = f"{owner}.{node.attr}"
                if sub in self.a.modules:
                    self._check_private_module(sub, node.lineno)
                else:
                    self._private(owner, node.attr, node.lineno, "attribute")

    def _resolve_expr(self, expr: ast.expr) -> str | None:
        if isinstance(expr, ast.Name):
            return self.bindings.get(expr.id)
        if isinstance(expr, ast.Attribute):
            owner = self._resolve_expr(expr.value)
            if owner is not None and f"{owner}.{expr.attr}" in self.a.modules:
                return f"{owner}.{expr.attr}"
        return None

    def _walk(self, body: Iterable[ast.stmt], tc: bool, fn: bool, prefix: str) -> None:
        for node in body:
            if isinstance(node, ast.Import):
                self._import(node, tc, fn)
            elif isinstance(node, ast.ImportFrom):
                self._import_from(node, tc, fn)
            elif isinstance(node, ast.If) and _is_type_checking(node.test):
                self._walk(node.body, True, fn, prefix)
                self._walk(node.orelse, tc, fn, prefix)
                continue
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                qual = prefix + node.name
                end = node.end_lineno or node.lineno
                self.a.functions.append(
                    Function(qual, self.m.path, node.lineno, end - node.lineno + 1)
                )
                self._walk(node.body, tc, True, qual + ".")
            elif isinstance(node, ast.ClassDef):
                self._walk(node.body, tc, fn, prefix + node.name + ".")
            else:
                for child_body in _child_bodies(node):
                    self._walk(child_body, tc, fn, prefix)

    def _import(self, node: ast.Import, tc: bool, fn: bool) -> None:
        for alias in node.names:
            if not self._inside(alias.name):
                continue
            target = self._known_prefix(alias.name)
            if target is None:
                continue
            if target != self.m.name:
                self._edge(target, node, tc, fn)
            self._check_private_module(target, node.lineno)
            if alias.asname:
                self.bindings[alias.asname] = target
            else:
                top = alias.name.split(".")[0]
                if top in self.a.modules:
                    self.bindings[top] = top

    def _import_from(self, node: ast.ImportFrom, tc: bool, fn: bool) -> None:
        base = self._absolute(node.module, node.level)
        if base is None or not self._inside(base):
            return
        base_mod = self._known_prefix(base)
        if base_mod is None:
            return
        for alias in node.names:
            sub = f"{base}.{alias.name}"
            if sub in self.a.modules:
                target, name = sub, None
            else:
                target, name = base_mod, alias.name
            if target != self.m.name:
                self._edge(target, node, tc, fn)
            self._check_private_module(target, node.lineno)
            if name is not None and name != "*" and is_private(name) and target != self.m.name:
                self._private(target, name, node.lineno, "import")
            if name is None:
                self.bindings[alias.asname or alias.name] = target


def _child_bodies(node: ast.stmt) -> list[list[ast.stmt]]:
    """The statement lists nested in a compound statement (if/for/while/with/try/match)."""
    out: list[list[ast.stmt]] = []
    for attr in ("body", "orelse", "finalbody"):
        value = getattr(node, attr, None)
        if isinstance(value, list) and value and isinstance(value[0], ast.stmt):
            out.append(value)
    for handler in getattr(node, "handlers", []) or []:
        out.append(handler.body)
    for case in getattr(node, "cases", []) or []:
        out.append(case.body)
    return out


def scan(root: str | Path, package: str = PACKAGE) -> Analysis:
    """Read every ``.py`` file of ``root/package`` (``root`` being a checkout)."""
    root = Path(root).resolve()
    analysis = Analysis(root=root, package=package)
    files = sorted(p for p in (root / package).rglob("*.py") if "__pycache__" not in p.parts)
    trees: dict[str, ast.Module] = {}
    for p in files:
        rel = p.relative_to(root)
        name, is_pkg = _module_name(rel)
        text = p.read_text(encoding="utf-8")
        analysis.modules[name] = ModuleInfo(name, rel.as_posix(), is_pkg, len(text.splitlines()))
        trees[name] = ast.parse(text, filename=str(p))
    for name, tree in trees.items():
        _FileScanner(analysis, analysis.modules[name]).scan(tree)
    return analysis


# -- graphs --------------------------------------------------------------------------------------


def _sccs(nodes: Iterable[str], succ: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components (iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    for start in sorted(nodes):
        if start in index:
            continue
        work: list[tuple[str, list[str]]] = [(start, sorted(succ.get(start, ())))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            v, todo = work[-1]
            if todo:
                w = todo.pop(0)
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, sorted(succ.get(w, ()))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                out.append(sorted(comp))
    return out


def _cycles(nodes: set[str], succ: dict[str, set[str]]) -> list[list[str]]:
    comps = [c for c in _sccs(nodes, succ) if len(c) > 1 or c[0] in succ.get(c[0], set())]
    return sorted(comps)


def shortest_cycle(component: list[str], succ: dict[str, set[str]]) -> list[str]:
    """One shortest cycle through the first member of ``component`` (for messages)."""
    start = component[0]
    members = set(component)
    if start in succ.get(start, set()):
        return [start, start]
    parent: dict[str, str] = {}
    queue = deque([start])
    seen = {start}
    while queue:
        v = queue.popleft()
        for w in sorted(succ.get(v, ())):
            if w not in members:
                continue
            if w == start:
                path = [v]
                while path[-1] != start:
                    path.append(parent[path[-1]])
                return list(reversed(path)) + [start]
            if w not in seen:
                seen.add(w)
                parent[w] = v
                queue.append(w)
    return component


def runtime_edges(a: Analysis, skip: Callable[[str], bool] | None = None) -> list[Edge]:
    """Edges that run (not under TYPE_CHECKING), without those from or to a module whose path
    ``skip`` accepts."""
    return [
        e
        for e in a.edges
        if not e.type_checking
        and not (skip and (skip(a.path_of(e.source)) or skip(a.path_of(e.target))))
    ]


def module_graph(a: Analysis, skip: Callable[[str], bool] | None = None) -> dict[str, set[str]]:
    succ: dict[str, set[str]] = {m: set() for m in a.modules}
    for e in runtime_edges(a, skip):
        succ[e.source].add(e.target)
    return succ


def module_cycles(a: Analysis, skip: Callable[[str], bool] | None = None) -> list[list[str]]:
    return _cycles(set(a.modules), module_graph(a, skip))


def subpackage_graph(a: Analysis) -> dict[str, set[str]]:
    succ: dict[str, set[str]] = {subpackage_of(m): set() for m in a.modules}
    for e in runtime_edges(a):
        s, t = subpackage_of(e.source), subpackage_of(e.target)
        if s != t:
            succ[s].add(t)
    return succ


def subpackage_cycles(a: Analysis) -> list[list[str]]:
    succ = subpackage_graph(a)
    return _cycles(set(succ), succ)


def edges_within(a: Analysis, component: list[str], by_subpackage: bool = False) -> list[Edge]:
    """The runtime edges between members of one cycle (what to cut)."""
    members = set(component)
    key = subpackage_of if by_subpackage else (lambda m: m)
    out = []
    for e in runtime_edges(a):
        s, t = key(e.source), key(e.target)
        if s in members and t in members and (s != t or not by_subpackage):
            out.append(e)
    return out


def private_uses(a: Analysis, skip: Callable[[str], bool] | None = None) -> list[PrivateUse]:
    """Private cross-module uses, without those from or to a module whose path ``skip``
    accepts."""
    out = []
    for u in a.private_uses:
        if skip and (skip(u.path) or skip(a.path_of(u.target))):
            continue
        out.append(u)
    return sorted(set(out), key=lambda u: (u.path, u.line, u.target, u.name or ""))


# -- layer rules --------------------------------------------------------------------------------

#: Top-level modules of the ROS 2 client side: rclpy, the ROS launch system and the message /
#: interface packages (any ``*_msgs``, ``*_srvs`` or ``*_interfaces`` counts too, see
#: :func:`is_ros_module`).  rosbags (the bag layer) is not one: it is plain Python.
ROS_MODULES = frozenset(
    {
        "rclpy",
        "rcl_interfaces",
        "builtin_interfaces",
        "std_msgs",
        "sensor_msgs",
        "geometry_msgs",
        "diagnostic_msgs",
        "rosgraph_msgs",
        "tf2_msgs",
        "tf2_ros",
        "visualization_msgs",
        "launch",
        "launch_ros",
        "rosidl_runtime_py",
        "message_filters",
        "ament_index_python",
    }
)


def is_ros_module(name: str) -> bool:
    """``name`` (dotted) belongs to the ROS 2 client side (:data:`ROS_MODULES`)."""
    top = name.split(".")[0]
    return top in ROS_MODULES or top.endswith(("_msgs", "_srvs", "_interfaces"))


@dataclass(frozen=True)
class ForeignImport:
    """File ``path`` (line ``line``) imports the module ``module``, which its layer may not."""

    path: str
    line: int
    module: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: imports {self.module}"


def _imported_names(tree: ast.Module) -> list[tuple[int, str]]:
    """Every absolute module an ``import``, a ``from ... import`` or an
    ``importlib.import_module("...")`` / ``__import__("...")`` call with a literal name names,
    anywhere in the file (functions and ``TYPE_CHECKING`` blocks included)."""
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module))
        elif isinstance(node, ast.Call) and node.args:
            fn = node.func
            called = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", "")
            arg = node.args[0]
            if called in ("import_module", "__import__") and isinstance(arg, ast.Constant):
                if isinstance(arg.value, str) and not arg.value.startswith("."):
                    out.append((node.lineno, arg.value))
    return out


def foreign_imports(
    root: str | Path,
    is_foreign: Callable[[str], bool],
    allowed: Callable[[str], bool],
    package: str = PACKAGE,
) -> list[ForeignImport]:
    """Imports of a module that ``is_foreign`` accepts, in files of ``root/package`` whose path
    (relative to ``root``, posix) ``allowed`` rejects: the breaches of a layer rule such as
    "only ``nodes/`` imports rclpy"."""
    root = Path(root).resolve()
    out = []
    for p in sorted((root / package).rglob("*.py")):
        rel = p.relative_to(root).as_posix()
        if "__pycache__" in p.parts or allowed(rel):
            continue
        tree = ast.parse(p.read_text(encoding="utf-8"), filename=str(p))
        out += [ForeignImport(rel, n, m) for n, m in _imported_names(tree) if is_foreign(m)]
    return sorted(set(out), key=lambda f: (f.path, f.line, f.module))


def lines_per_subpackage(a: Analysis) -> dict[str, int]:
    """Physical lines per subpackage folder; ``(top-level modules)`` for the package's own
    files."""
    out: dict[str, int] = {}
    for m in a.modules.values():
        parts = Path(m.path).parts
        key = f"{parts[1]}/" if len(parts) > 2 else "(top-level modules)"
        out[key] = out.get(key, 0) + m.lines
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def longest_functions(a: Analysis, n: int = 10) -> list[Function]:
    return sorted(a.functions, key=lambda f: (-f.lines, f.path, f.line))[:n]


def report(a: Analysis) -> dict:
    """Everything ``scripts/arch_report.py`` prints, as JSON-ready data."""
    mod_succ = module_graph(a)
    sub_succ = subpackage_graph(a)
    mcyc = module_cycles(a)
    scyc = subpackage_cycles(a)
    return {
        "root": str(a.root),
        "modules": len(a.modules),
        "import_edges": len(a.edges),
        "module_cycles": [
            {
                "modules": c,
                "example": shortest_cycle(c, mod_succ),
                "edges": [
                    f"{e.path}:{e.line}: {e.source} -> {e.target}" for e in edges_within(a, c)
                ],
            }
            for c in mcyc
        ],
        "subpackage_cycles": [
            {
                "subpackages": c,
                "example": shortest_cycle(c, sub_succ),
                "edges": [
                    f"{e.path}:{e.line}: {e.source} -> {e.target}"
                    for e in edges_within(a, c, by_subpackage=True)
                ],
            }
            for c in scyc
        ],
        "private_uses": [str(u) for u in private_uses(a)],
        "lines_per_subpackage": lines_per_subpackage(a),
        "total_lines": sum(m.lines for m in a.modules.values()),
        "longest_functions": [
            {"name": f.qualname, "where": f"{f.path}:{f.line}", "lines": f.lines}
            for f in longest_functions(a)
        ],
    }

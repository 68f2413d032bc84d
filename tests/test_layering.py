"""The layering rules of docs/architecture.md as a test, checked on the import graph TRANSITIVELY
(module A imports B, B imports C: A depends on C):

1. ``swarm/`` never imports ``world/`` nor ``knowledge/`` — nor ``tools/``, which imports both.
2. ``world/`` imports, of the other project packages, only ``swarm.wire`` (and its submodules),
   ``swarm.errors`` and the data package ``configs`` (the ``swarm`` package's ``__init__`` runs on
   the way and is followed like any module); so never ``knowledge/``: the truth does not depend
   on what the robots believe.
3. The world, robot and knowledge cores — every module of ``swarm/``, ``world/`` and
   ``knowledge/`` that is not a node adapter — import no ``zenoh``: not themselves (not even
   inside a function), and not through the modules they import at import time, so a core can be
   imported (and tested) without zenoh.
   A deferred import of an adapter (inside a function body) is allowed: it is how a package
   offers its adapter lazily (``swarm/node/__init__.py``'s ``RobotNode``). A node adapter is
   ``swarm/transport.py`` (or a ``transport`` package), a module of a ``node/`` package named
   ``adapter`` (``swarm/node/adapter.py``, ``world/node/adapter.py``), or a module whose name
   ends in ``_node`` (``tools/record_node.py``, ``tools/linkloss_node.py``, ...). The world and robot cores
   importing each other is ruled out by 1 and 2.
4. Only node adapters import ``zenoh`` directly; in ``tools/`` those are the ``*_node.py`` tools
   and ``tools/swarm_cli.py``. Tools may import everything else (node modules included), so
   there is no transitive zenoh rule for them.
5. ``configs/`` is data (the shipped maps, sensor types and Zenoh configs, found through
   importlib.resources): everyone may import it, and it imports none of swarm, world, tools nor
   zenoh.
6. ``importlib.import_module("x")`` and ``__import__("x")`` with a literal name are imports like
   any other; a dynamic import whose name is not a literal cannot be checked and is itself a
   violation.
7. ``knowledge/`` (what the robots believe) imports no module of the ground truth's state: of
   ``world/`` only the shared descriptions and solvers (:data:`WORLD_SHARED`: the map, its
   geometry, the wind and its solver, the cache, the map readers), of ``swarm/`` only the grids
   it builds and the errors, and no ``tools/``. Every module of ``world/`` is either shared or
   truth (:data:`WORLD_TRUTH`), and a shared module imports only shared modules, so the rule holds
   through them.

Imports are read from the AST of every ``.py`` file of the five packages — relative imports
resolved, imports inside functions and ``if``/``try`` blocks included (rules 1, 2, 5 and 7 count
every import; rule 3 follows only import-time ones from module to module) — and importing
``a.b.c`` counts as importing ``a`` and ``a.b`` too (their ``__init__`` runs first), as does
importing a module of a package."""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("swarm", "world", "knowledge", "tools", "configs")
CODE = ("swarm", "world", "knowledge", "tools")  # configs/ is data
CORES = ("swarm", "world", "knowledge", "configs")  # no zenoh, not even through an import
WORLD_MAY_IMPORT = ("swarm.wire", "swarm.errors")
# world/ as two kinds of module. Shared: descriptions of the environment and the solvers that turn
# a description into fields — the truth builds its world from them and the robots' model its own
# belief, each from its own description. Truth: the ground truth's state (the gas, the bodies, the
# simulation, the trial's draws and its default physics, the world node).
WORLD_SHARED = (
    "world",  # the package's __init__
    "world.maps",
    "world.rosmap",
    "world.gaden",
    "world.geometry",
    "world.flow",
    "world.wind",
    "world.cache",
)
WORLD_TRUTH = (
    "world.filaments",
    "world.kinematics",
    "world.simulation",
    "world.scenario",
    "world.physics",
    "world.node",
)
KNOWLEDGE_MAY_IMPORT = ("swarm", "swarm.grids", "swarm.errors", *WORLD_SHARED)  # "swarm": the package's __init__
ZENOH_TOOLS = ("swarm_cli",)  # tools/ modules besides *_node.py that may import zenoh


@dataclass
class Module:
    name: str  # dotted name, "swarm.wire" for swarm/wire/__init__.py
    rel: Path  # path relative to the root
    imports: set[str] = field(default_factory=set)  # dotted names imported directly, anywhere
    eager: set[str] = field(default_factory=set)  # those imported at import time (not in a function)
    problems: list[str] = field(default_factory=list)  # unresolvable or dynamic imports

    @property
    def package(self) -> str:
        return self.name.split(".")[0]

    @property
    def is_adapter(self) -> bool:
        """A node adapter or transport module: the only modules that may import zenoh."""
        stem, parts = self.rel.stem, self.rel.parts
        if stem.endswith("_node") or self.rel.with_suffix("").parts[-2:] == ("swarm", "transport"):
            return True
        if "transport" in parts[1:-1]:
            return True
        if len(parts) >= 3 and parts[-2] == "node" and stem == "adapter":
            return True
        return self.package == "tools" and stem in ZENOH_TOOLS


def _module_name(rel: Path) -> tuple[str, bool]:
    parts = rel.with_suffix("").parts
    if parts[-1] == "__init__":
        return ".".join(parts[:-1]), True
    return ".".join(parts), False


def _prefixes(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts) + 1)]


def _resolve_relative(module: str, is_package: bool, level: int, target: str | None) -> str | None:
    """The absolute name of ``from <level dots><target> import …`` in ``module``; None if it
    climbs above the top-level package."""
    base = module.split(".") if is_package else module.split(".")[:-1]
    if level - 1 > len(base) - 1:
        return None
    base = base[: len(base) - (level - 1)]
    return ".".join([*base, *([target] if target else [])])


def _literal(node: ast.AST | None) -> str | None:
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


def _dynamic_import(call: ast.Call) -> tuple[bool, ast.AST | None, ast.AST | None]:
    """(is a dynamic import, its name argument, its package argument) for importlib.import_module
    (however it was imported) and __import__."""
    func = call.func
    name = func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else None
    if name not in ("import_module", "__import__"):
        return False, None, None
    arg = call.args[0] if call.args else next((k.value for k in call.keywords if k.arg == "name"), None)
    pkg = (
        call.args[1]
        if name == "import_module" and len(call.args) > 1
        else next((k.value for k in call.keywords if k.arg == "package"), None)
        if name == "import_module"
        else None
    )
    return True, arg, pkg


def _walk(tree: ast.AST):
    """(node, deferred) for every node: deferred when it is inside a function body (it runs when
    the function is called, not when the module is imported)."""
    stack = [(tree, False)]
    while stack:
        node, deferred = stack.pop()
        yield node, deferred
        inside = deferred or isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
        stack.extend((child, inside) for child in ast.iter_child_nodes(node))


def _imports_of(node: ast.AST, module: str, is_package: bool) -> tuple[list[tuple[str, tuple[str, ...]]], str | None]:
    """What one AST node imports: [(target, names)] and a problem, if any."""
    if isinstance(node, ast.Import):
        return [(alias.name, ()) for alias in node.names], None
    if isinstance(node, ast.ImportFrom):
        target = node.module
        if node.level:
            target = _resolve_relative(module, is_package, node.level, node.module)
            if target is None:
                return [], f"relative import beyond the top-level package (line {node.lineno})"
        return [(target, tuple(a.name for a in node.names))], None
    if isinstance(node, ast.Call):
        dynamic, arg, pkg = _dynamic_import(node)
        if not dynamic:
            return [], None
        target = _literal(arg)
        if target is not None and target.startswith("."):
            anchor = _literal(pkg)
            level = len(target) - len(target.lstrip("."))
            target = None if anchor is None else _resolve_relative(anchor, True, level, target.lstrip(".") or None)
        if target is None:
            return [], (
                f"dynamic import with a name that is not a literal string (line {node.lineno}): "
                "its layering cannot be checked"
            )
        return [(target, ())], None
    return [], None


def scan(root: Path) -> dict[str, Module]:
    """Every module of the project packages with the names it imports directly."""
    found: dict[str, tuple[Path, bool]] = {}
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            rel = path.relative_to(root)
            name, is_package = _module_name(rel)
            found[name] = (rel, is_package)
    modules = {}
    for name, (rel, is_package) in found.items():
        mod = Module(name, rel)
        tree = ast.parse((root / rel).read_text(), filename=str(rel))
        for node, deferred in _walk(tree):
            imports, problem = _imports_of(node, name, is_package)
            if problem:
                mod.problems.append(problem)
            for target, names in imports:
                # `from a.b import c`: a.b.c when that is a module, else a name of a.b
                targets = set(_prefixes(target)) | {f"{target}.{n}" for n in names if f"{target}.{n}" in found}
                mod.imports.update(targets)
                if not deferred:
                    mod.eager.update(targets)
        parent = name.rpartition(".")[0]
        if parent in found:  # whoever imports this module runs its package's __init__ first
            mod.imports.add(parent)
            mod.eager.add(parent)
        mod.imports.discard(name)
        mod.eager.discard(name)
        modules[name] = mod
    return modules


def reach(modules: dict[str, Module], start: str, eager: bool = False) -> dict[str, list[str]]:
    """Every name ``start`` imports directly or through project modules, each with one import
    chain (start first) that leads to it; ``eager``: only what importing ``start`` imports (no
    import inside a function body). Modules outside the project are leaves."""
    chains: dict[str, list[str]] = {}
    stack = [(start, [start])]
    while stack:
        name, chain = stack.pop()
        for target in sorted(modules[name].eager if eager else modules[name].imports):
            if target in chains or target == start:
                continue
            chains[target] = [*chain, target]
            if target in modules:
                stack.append((target, chains[target]))
    return chains


def _allowed_for_world(name: str) -> bool:
    top = name.split(".")[0]
    if top in ("world", "configs") or top not in PACKAGES:
        return True
    if name == "swarm":  # the package's __init__; what it imports is checked in turn
        return True
    return any(name == ok or name.startswith(ok + ".") for ok in WORLD_MAY_IMPORT)


def _via(chains: dict[str, list[str]], target: str) -> str:
    chain = chains[target]
    return f" (via {' -> '.join(chain[1:-1])})" if len(chain) > 2 else ""


def _listed(chains: dict[str, list[str]], bad: list[str]) -> str:
    """The forbidden names of ``bad`` worth naming: the first forbidden module of each chain (what
    it imports in turn is its own affair), and a.b rather than a (importing a.b imports a)."""
    first = [t for t in bad if not set(chains[t][1:-1]) & set(bad)]
    return "; ".join(f"{t}{_via(chains, t)}" for t in first if not any(o.startswith(t + ".") for o in first))


def _within(name: str, modules: tuple[str, ...]) -> bool:
    return any(name == m or name.startswith(m + ".") for m in modules)


def _allowed_for_knowledge(name: str) -> bool:
    top = name.split(".")[0]
    if top in ("knowledge", "configs") or top not in PACKAGES:
        return True
    if top in ("world", "swarm"):  # exact names: a shared module's submodules are not shared by that
        return name in KNOWLEDGE_MAY_IMPORT
    return False


def _forbidden(mod: Module, name: str) -> bool:
    """Whether module ``mod`` may not depend on ``name`` (rules 1, 2, 5 and 7)."""
    top = name.split(".")[0]
    if mod.package == "swarm":
        return top in ("world", "knowledge", "tools")
    if mod.package == "world":
        if mod.name in WORLD_SHARED and top == "world":
            return name not in WORLD_SHARED  # a shared module stays shared: it imports no truth
        return not _allowed_for_world(name)  # (so no knowledge/ either: rule 2)
    if mod.package == "knowledge":
        return not _allowed_for_knowledge(name)
    if mod.package == "configs":
        return top in CODE
    return False


def rule(mod: Module, bad: list[str]) -> str:
    if mod.package == "world" and mod.name in WORLD_SHARED and all(t.startswith("world") for t in bad):
        return "world/ shared module imports {} (a shared description or solver imports only shared world modules)"
    return {
        "swarm": "swarm/ imports {}",
        "world": "world/ imports {} (only swarm.wire and swarm.errors and configs are allowed)",
        "knowledge": "knowledge/ imports {} (only the shared world modules, swarm.grids, swarm.errors and configs)",
        "configs": "configs/ (data) imports {}",
    }[mod.package]


def violations(root: Path) -> list[str]:
    modules = scan(root)
    found = []
    for name in sorted(modules):
        mod = modules[name]
        rel = mod.rel.as_posix()
        found += [f"{rel}: {problem}" for problem in mod.problems]
        chains = reach(modules, name)
        if bad := [t for t in sorted(chains) if _forbidden(mod, t)]:
            found.append(f"{rel}: " + rule(mod, bad).format(_listed(chains, bad)))
        if mod.is_adapter:
            continue
        if mod.package in CORES:
            # a core imports no zenoh itself (not even in a function) and nothing that imports it
            # when imported; a deferred import of an adapter is how a package offers it lazily
            at_import = reach(modules, name, eager=True)
            if "zenoh" in mod.imports or "zenoh" in at_import:
                how = "" if "zenoh" in mod.imports else _via(at_import, "zenoh")
                found.append(
                    f"{rel}: imports zenoh{how} outside a node adapter/transport module (a world or robot core module)"
                )
        elif "zenoh" in mod.imports:
            found.append(f"{rel}: imports zenoh outside a node adapter/transport module")
    return found


def test_project_respects_layering():
    assert violations(ROOT) == []


def test_the_project_checker_sees_the_real_graph():
    """Guards against a checker that passes because it reads nothing: today's tree has these edges."""
    modules = scan(ROOT)
    zenoh_users = {n for n, m in modules.items() if "zenoh" in m.imports}
    assert {n.split(".")[0] for n in zenoh_users} == {"swarm", "world", "tools"}, zenoh_users  # the node adapters
    assert all(modules[n].is_adapter for n in zenoh_users)
    assert any("swarm.wire" in reach(modules, n) for n in modules if n.startswith("world."))  # the world node
    assert {"world.simulation", "swarm.robot"} <= set(reach(modules, "tools.batch"))
    assert not modules["swarm.robot"].is_adapter and not modules["world.simulation"].is_adapter
    # the robots' model is built on the shared solvers, and the mission builder sees both sides
    assert {"world.wind", "world.maps", "swarm.grids", "knowledge.plume_models"} <= set(
        reach(modules, "knowledge.build")
    )
    assert {"knowledge.build", "world.simulation"} <= set(reach(modules, "tools.mission.build"))


def test_every_world_module_is_shared_or_truth():
    """A new world module must be classified, so rule 7 knows whether the robots' model may use it."""
    world = [n for n in scan(ROOT) if n.split(".")[0] == "world"]
    unclassified = [n for n in world if n not in WORLD_SHARED and not _within(n, WORLD_TRUTH)]
    assert unclassified == [], f"add these to WORLD_SHARED or WORLD_TRUTH: {unclassified}"
    assert not set(WORLD_SHARED) & {n for n in world if _within(n, WORLD_TRUTH)}
    assert set(WORLD_SHARED) | set(WORLD_TRUTH) <= set(world)  # no stale names


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for p in PACKAGES:
        (tmp_path / p).mkdir(exist_ok=True)
        (tmp_path / p / "__init__.py").touch()
    for rel, source in files.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(source)
    return tmp_path


@pytest.mark.parametrize(
    "files, expected",
    [
        # direct imports
        ({"swarm/bad.py": "import world.maps\n"}, "swarm/bad.py: swarm/ imports world"),
        ({"swarm/bad.py": "from world import plume\n"}, "swarm/bad.py: swarm/ imports world"),
        ({"swarm/bad.py": "from tools.batch import build_world\n"}, "swarm/bad.py: swarm/ imports tools"),
        ({"world/bad.py": "from swarm.estimator import rank\n"}, "only swarm.wire and swarm.errors"),
        ({"world/bad.py": "import tools.batch\n"}, "world/bad.py: world/ imports tools"),
        # the robots' model and the truth (rule 7)
        ({"swarm/bad.py": "from knowledge.plume import PlumeModel\n"}, "swarm/bad.py: swarm/ imports knowledge"),
        ({"world/bad.py": "from knowledge import plume\n"}, "world/bad.py: world/ imports knowledge"),
        ({"knowledge/bad.py": "from world.simulation import World\n"}, "knowledge/ imports world.simulation"),
        ({"knowledge/bad.py": "import world.filaments\n"}, "knowledge/ imports world.filaments"),
        ({"knowledge/bad.py": "def f():\n    from world.node import machine\n"}, "knowledge/ imports world.node"),
        ({"knowledge/bad.py": "from swarm.robot import Robot\n"}, "knowledge/ imports swarm.robot"),
        ({"knowledge/bad.py": "import tools.mission\n"}, "knowledge/ imports tools.mission"),
        ({"knowledge/bad.py": "import zenoh\n"}, "knowledge/bad.py: imports zenoh outside"),
        ({"world/maps.py": "from world.physics import world_params\n"}, "world/ shared module imports world.physics"),
        (
            {"configs/__init__.py": "from world.maps import MapSpec\n"},
            "configs/__init__.py: configs/ (data) imports world",
        ),
        ({"configs/__init__.py": "import zenoh\n"}, "configs/__init__.py: imports zenoh outside"),
        ({"world/bad.py": "import zenoh\n"}, "world/bad.py: imports zenoh outside a node adapter"),
        ({"swarm/robot.py": "import zenoh.handlers\n"}, "swarm/robot.py: imports zenoh outside a node adapter"),
        ({"tools/bad.py": "import zenoh\n"}, "tools/bad.py: imports zenoh outside a node adapter"),
        ({"swarm/node/machine.py": "from zenoh import Session\n"}, "swarm/node/machine.py: imports zenoh"),
        ({"world/node/checkpoint.py": "import zenoh\n"}, "world/node/checkpoint.py: imports zenoh"),
        # imports inside a function are imports
        ({"swarm/bad.py": "def f():\n    from world import maps\n"}, "swarm/bad.py: swarm/ imports world"),
        (
            {"swarm/robot.py": "class R:\n    def run(self):\n        import zenoh\n"},
            "swarm/robot.py: imports zenoh outside",
        ),
        # relative imports
        (
            {
                "swarm/sub/__init__.py": "",
                "swarm/sub/bad.py": "from .. import transport\n",
                "swarm/transport.py": "import zenoh\n",
            },
            "swarm/sub/bad.py: imports zenoh (via swarm.transport) outside",
        ),
        ({"world/bad.py": "from ..swarm import estimator\n"}, "beyond the top-level package"),
        # dynamic imports with a literal name, and without one
        (
            {"swarm/bad.py": "import importlib\nimportlib.import_module('world.maps')\n"},
            "swarm/bad.py: swarm/ imports world",
        ),
        (
            {"swarm/bad.py": "from importlib import import_module\nimport_module('tools.batch')\n"},
            "swarm/ imports tools",
        ),
        (
            {"swarm/bad.py": "import importlib\nimportlib.import_module('.maps', 'world')\n"},
            "swarm/ imports world.maps",
        ),
        ({"swarm/robot.py": "__import__('zenoh')\n"}, "swarm/robot.py: imports zenoh outside"),
        ({"world/bad.py": "import importlib\nname = 'swarm.robot'\nimportlib.import_module(name)\n"}, "not a literal"),
        ({"swarm/bad.py": "__import__(''.join(['ze', 'noh']))\n"}, "not a literal"),
    ],
)
def test_layering_check_catches_violations(tmp_path, files, expected):
    found = violations(_tree(tmp_path, files))
    assert len(found) == 1 and expected in found[0], found


@pytest.mark.parametrize(
    "files, culprit, expected",
    [
        # swarm -> swarm -> world: the swarm module that reaches world through another is flagged too
        (
            {"swarm/a.py": "import swarm.b\n", "swarm/b.py": "from world.maps import MapSpec\n"},
            "swarm/a.py",
            "swarm/ imports world.maps (via swarm.b)",
        ),
        # swarm -> tools -> world, through a relative import
        (
            {
                "swarm/a.py": "from . import b\n",
                "swarm/b.py": "from tools import batch\n",
                "tools/batch.py": "import world.maps\n",
            },
            "swarm/a.py",
            "swarm/ imports tools.batch (via swarm.b)",
        ),
        # swarm/sub/a.py -> (relative) swarm.helper -> world
        (
            {
                "swarm/sub/__init__.py": "",
                "swarm/sub/a.py": "from ..helper import f\n",
                "swarm/helper.py": "import world.maps\n",
            },
            "swarm/sub/a.py",
            "swarm/ imports world.maps (via swarm.helper)",
        ),
        # knowledge -> a shared world module -> a truth module: the model reaches the truth through it
        (
            {"knowledge/a.py": "from world.wind import load_wind\n", "world/wind.py": "import world.scenario\n"},
            "knowledge/a.py",
            "knowledge/ imports world.scenario (via world.wind)",
        ),
        # knowledge -> tools -> world.simulation
        (
            {
                "knowledge/a.py": "from . import b\n",
                "knowledge/b.py": "from tools import batch\n",
                "tools/batch.py": "import world.simulation\n",
            },
            "knowledge/a.py",
            "knowledge/ imports tools.batch (via knowledge.b)",
        ),
        # world -> swarm.wire -> swarm.grids: the wire may not pull in the rest of swarm for world
        (
            {
                "world/a.py": "from swarm.wire import Wire\n",
                "swarm/wire/__init__.py": "from swarm.grids import BeliefGrid\n",
            },
            "world/a.py",
            "world/ imports swarm.grids (via swarm.wire)",
        ),
        # world -> swarm/__init__ -> swarm.robot
        (
            {
                "world/a.py": "import swarm.errors\n",
                "swarm/__init__.py": "from swarm import robot\n",
                "swarm/robot.py": "",
            },
            "world/a.py",
            "world/ imports swarm.robot (via swarm)",
        ),
        # a core module that imports an adapter reaches zenoh through it
        (
            {"swarm/robot.py": "from swarm.transport import open_session\n", "swarm/transport.py": "import zenoh\n"},
            "swarm/robot.py",
            "imports zenoh (via swarm.transport)",
        ),
        # a state machine whose package __init__ imports the adapter cannot be imported without zenoh
        (
            {
                "world/node/__init__.py": "from .adapter import WorldNode\n",
                "world/node/adapter.py": "import zenoh\n",
                "world/node/machine.py": "import numpy\n",
                "world/a.py": "from world.node import machine\n",
            },
            "world/node/machine.py",
            "imports zenoh (via world.node -> world.node.adapter)",
        ),
    ],
)
def test_layering_check_follows_imports_transitively(tmp_path, files, culprit, expected):
    found = violations(_tree(tmp_path, files))
    mine = [v for v in found if v.startswith(culprit + ":")]
    assert len(mine) == 1 and expected in mine[0], found


def test_layering_allows_the_permitted_imports(tmp_path):
    root = _tree(
        tmp_path,
        {
            "world/ok.py": "from swarm.wire import encode\nfrom swarm.errors import MapError\nimport numpy\n"
            "import configs\n",
            "configs/__init__.py": "from importlib import resources\n",
            "swarm/sensor.py": "import configs\n",
            "world/rel.py": "from . import ok\nfrom .ok import encode\n",
            "swarm/errors.py": "from pathlib import Path\n",
            "swarm/wire/__init__.py": "from .codecs import encode\nfrom swarm.errors import GslError\nimport msgpack\n",
            "swarm/wire/codecs.py": "import zstandard\n",
            "swarm/robot_node.py": "import zenoh\nfrom swarm.transport import open_session\n",
            "swarm/transport.py": "import zenoh\n",
            "swarm/node/adapter.py": "import zenoh\nfrom swarm.node.machine import RobotMachine\n",
            # the package offers its adapter lazily (PEP 562): importing the machine imports no zenoh
            "swarm/node/__init__.py": "from swarm.node.machine import RobotMachine\n\n\ndef __getattr__(name):\n"
            "    from swarm.node.adapter import RobotNode\n    return RobotNode\n",
            "swarm/node/machine.py": "from swarm.robot import Robot\n",
            "world/node/adapter.py": "import zenoh\nfrom .machine import WorldMachine\n",
            "world/node/machine.py": "from world.simulation import World\nfrom world.node.checkpoint import read\n",
            "world/node/checkpoint.py": "import numpy\n",
            "world/world_node.py": "import zenoh\n",
            # the robots' model on the shared descriptions and solvers; the tools see both sides
            "knowledge/__init__.py": "",
            "knowledge/plume.py": "from world.flow import WindField\nfrom world.cache import content_key\n",
            "knowledge/build.py": "from . import plume\nfrom world.wind import load_wind\n"
            "from world.geometry import rasterize\nfrom world.maps import MapSpec\nimport world.rosmap, world.gaden\n"
            "from swarm.grids import BeliefGrid\nfrom swarm.errors import MapError\nimport configs\nimport scipy\n",
            "world/wind.py": "from world.maps import MapSpec\nfrom world.flow import WindField\n",
            "tools/mission.py": "from knowledge.build import build\nfrom world.simulation import World\n",
            "tools/ok.py": "import world.maps\nimport swarm.fusion\nimport importlib\n"
            "importlib.import_module('world.maps')\n",
            # tools may import node modules, so they reach zenoh through them
            "tools/swarm_cli.py": "import zenoh\nfrom swarm.node.adapter import RobotNode\n"
            "from world.node.adapter import WorldNode\n",
            "tools/record_node.py": "import zenoh\n",
            "tools/launcher.py": "from tools.swarm_cli import main\nfrom world.node.adapter import WorldNode\n",
        },
    )
    assert violations(root) == []


def test_a_module_in_a_node_package_is_an_adapter_only_by_its_name(tmp_path):
    root = _tree(
        tmp_path,
        {
            "swarm/node/adapter.py": "import zenoh\n",
            "swarm/node/helpers.py": "import zenoh\n",
            "world/adapter.py": "import zenoh\n",
        },
    )
    found = violations(root)
    assert [v.split(":")[0] for v in found] == ["swarm/node/helpers.py", "world/adapter.py"], found

"""DESIGN §3 as a test: swarm never imports world, world imports only swarm.protocol, and only
node/transport modules import zenoh."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("swarm", "world", "tools")


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # `from a.b import c` imports a.b.c or a name of a.b: recording a.b.c covers both
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def violations(root: Path) -> list[str]:
    found = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            rel = path.relative_to(root)
            is_transport = path.stem.endswith(("node", "transport")) or "transport" in path.parts
            for name in sorted(imported_modules(path)):
                top = name.split(".")[0]
                if package == "swarm" and top == "world":
                    found.append(f"{rel}: swarm/ imports {name}")
                if package == "world" and top == "swarm" and not (
                        name == "swarm.protocol" or name.startswith("swarm.protocol.")):
                    found.append(f"{rel}: world/ imports {name} (only swarm.protocol is allowed)")
                if top == "zenoh" and not is_transport:
                    found.append(f"{rel}: imports zenoh outside a node/transport module")
    return found


def test_project_respects_layering():
    assert violations(ROOT) == []


@pytest.mark.parametrize("package, source, expected", [
    ("swarm", "import world.maps\n", "swarm/ imports world"),
    ("swarm", "from world import plume\n", "swarm/ imports world"),
    ("world", "from swarm.estimator import rank\n", "only swarm.protocol"),
    ("world", "import zenoh\n", "outside a node/transport"),
    ("tools", "import zenoh\n", "outside a node/transport"),
])
def test_layering_check_catches_violations(tmp_path, package, source, expected):
    for p in PACKAGES:
        (tmp_path / p).mkdir()
    (tmp_path / package / "bad.py").write_text(source)
    found = violations(tmp_path)
    assert len(found) == 1 and expected in found[0]


def test_layering_allows_the_permitted_imports(tmp_path):
    for p in PACKAGES:
        (tmp_path / p).mkdir()
    (tmp_path / "world" / "ok.py").write_text("from swarm.protocol import encode\n")
    (tmp_path / "swarm" / "robot_node.py").write_text("import zenoh\n")
    (tmp_path / "tools" / "ok.py").write_text("import world.maps\nimport swarm.fusion\n")
    assert violations(tmp_path) == []

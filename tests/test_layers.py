"""The layers of DESIGN §3, enforced on the imports."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {
    "planner": {"pymavlink", "mcap", "rerun", "socket", "asyncio", "mission", "logs",
                "mavlink_bridge"},
    "mission": {"pymavlink", "mcap", "rerun", "socket"},
    "logs": {"pymavlink", "socket", "mavlink_bridge"},
    "mavlink_bridge": {"mcap", "rerun", "logs"},
}


def imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_respects_its_layer(package):
    for path in (ROOT / package).rglob("*.py"):
        bad = imports(path) & FORBIDDEN[package]
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"

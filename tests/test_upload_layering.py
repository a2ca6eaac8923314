"""DESIGN.md: mission and link are the only parts of gcs_planner that import pymavlink;
the arrows point one way (cli -> upload -> link -> mission -> plan)."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "gcs_planner"


def imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            out.add(("." * node.level) + (node.module or ""))
    return out


def test_only_mission_and_link_import_pymavlink():
    for path in PKG.rglob("*.py"):
        rel = path.relative_to(PKG).as_posix()
        if rel == "mission.py" or rel.startswith("link/"):
            continue
        assert not any(m.startswith("pymavlink") for m in imports(path)), rel


def test_link_and_mission_do_not_import_upward():
    upward = ("upload", "cli", "export", "flight", "dashboard")
    for path in [PKG / "mission.py", *(PKG / "link").glob("*.py")]:
        for m in imports(path):
            assert not any(m.lstrip(".").startswith(u) for u in upward), (path.name, m)
    assert not any(m.lstrip(".").startswith("link") for m in imports(PKG / "mission.py"))


def test_the_planner_core_is_pure():
    """DESIGN.md: the planner core takes and returns dataclasses and arrays; no sockets,
    processes, terminal or MAVLink (scenario.py alone reads files: it is the parser)."""
    core = ["scenario.py", "routes.py", "smoothing.py", "timing.py", "plan.py", "coordination.py",
            "errors.py", *(f"assignment/{p.name}" for p in (PKG / "assignment").glob("*.py"))]
    shell = ("socket", "threading", "subprocess", "asyncio", "pymavlink", "rich", "click",
             "matplotlib", "sitl_mock", "time.sleep")
    for rel in core:
        for m in imports(PKG / rel):
            name = m.lstrip(".")
            assert not any(name == s or name.startswith(s + ".") for s in shell), (rel, m)
            assert not any(name.startswith(u) for u in ("link", "upload", "flight", "cli", "dashboard")), (rel, m)

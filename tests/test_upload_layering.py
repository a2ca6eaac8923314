"""docs/design.md: mission and link are the only parts of gcs_planner that import pymavlink;
the arrows point one way (cli -> upload -> link -> mission -> plan); the planner core and
the flight's machines read no clock and start no thread; the mock is an independent peer."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "gcs_planner"
MOCK = Path(__file__).resolve().parent.parent / "sitl_mock"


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
    """docs/design.md: the planner core takes and returns dataclasses and arrays; no sockets,
    processes, terminal or MAVLink (scenario.py alone reads files: it is the parser)."""
    core = ["scenario.py", "routes.py", "timing.py", "plan.py", "coordination.py", "errors.py",
            *(f"{pkg}/{p.name}" for pkg in ("assignment", "smoothing") for p in (PKG / pkg).glob("*.py"))]
    shell = ("socket", "threading", "subprocess", "asyncio", "pymavlink", "rich", "click",
             "matplotlib", "sitl_mock", "select", "concurrent")
    for rel in core:
        for m in imports(PKG / rel):
            name = m.lstrip(".")
            assert not any(name == s or name.startswith(s + ".") for s in shell), (rel, m)
            assert not any(name.startswith(u) for u in ("link", "upload", "flight", "cli", "dashboard")), (rel, m)
        # the planner may time itself (perf_counter, reported as figures), never wait or read the time
        assert not [c for c in clock_reads(PKG / rel) if c != "time.perf_counter"], rel


#: What reading a clock, sleeping or starting a thread looks like in code.
CLOCK_CALLS = {"monotonic", "perf_counter", "time", "sleep", "Thread", "Timer", "ThreadPoolExecutor",
               "process_time", "now", "utcnow"}


def clock_reads(path: Path) -> list[str]:
    """Calls such as ``time.monotonic()``, ``sleep(1)``, ``datetime.now()``, ``Thread(...)``
    (``loop.now()`` of an injected clock excepted: the name before the dot is not a module)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        if isinstance(f, ast.Name) and f.id in CLOCK_CALLS:
            found.append(f.id)
        elif (isinstance(f, ast.Attribute) and f.attr in CLOCK_CALLS and isinstance(f.value, ast.Name)
              and f.value.id in ("time", "threading", "datetime", "concurrent", "asyncio")):
            found.append(f"{f.value.id}.{f.attr}")
    return found


def test_clock_reads_are_found(tmp_path):
    """The check above can fail: it sees the calls it forbids."""
    probe = tmp_path / "probe.py"
    probe.write_text("import time\nfrom time import sleep\nt = time.monotonic()\nsleep(0.1)\n"
                     "threading.Thread(target=f)\nx = loop.now()\n")
    assert clock_reads(probe) == ["time.monotonic", "sleep", "threading.Thread"]


def test_the_flight_machines_read_no_clock_and_start_no_thread():
    """Issue 13: the flight, its trackers, the clock mapping, the hold and the correction are
    machines fed ``now``; only link/loop.py (and the link's sockets) touch time and I/O."""
    machines = ["flight.py", "tracker.py", "clock.py", "hold.py", "coordination.py", "runner.py",
                "link/transfer.py", "link/commands.py"]
    io = ("socket", "threading", "subprocess", "asyncio", "time", "select", "concurrent", "sitl_mock")
    for rel in machines:
        for m in imports(PKG / rel):
            name = m.lstrip(".")
            assert not any(name == s or name.startswith(s + ".") for s in io), (rel, m)
        assert not clock_reads(PKG / rel), (rel, clock_reads(PKG / rel))


def test_the_uploads_are_tasks_of_the_loop():
    """Issue 13: mission, fence and rally uploads are tasks of the one I/O loop: no thread,
    no clock of their own (the loop's ``now``)."""
    io = ("socket", "threading", "subprocess", "asyncio", "time", "select", "concurrent")
    for rel in ("upload.py", "keepouts.py"):
        for m in imports(PKG / rel):
            name = m.lstrip(".")
            assert not any(name == s or name.startswith(s + ".") for s in io), (rel, m)
        assert not clock_reads(PKG / rel), (rel, clock_reads(PKG / rel))


def test_the_mock_imports_nothing_of_the_ground_station():
    for path in MOCK.rglob("*.py"):
        for m in imports(path):
            assert not m.startswith("gcs_planner"), (path.name, m)


def test_the_ground_station_imports_the_mock_only_where_it_starts_one():
    """No module-level import of sitl_mock: the CLI's embedded fleet is an optional import."""
    for path in PKG.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in tree.body:
            for sub in ast.walk(node):
                if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    break
                if isinstance(sub, ast.Import):
                    assert not any(a.name.startswith("sitl_mock") for a in sub.names), path
                elif isinstance(sub, ast.ImportFrom):
                    assert not (sub.module or "").startswith("sitl_mock"), path


def import_graph(pkg: Path) -> dict[str, set[str]]:
    """Module -> the modules of the same package it imports (at any level, TYPE_CHECKING too).

    Modules are dotted names relative to ``pkg``'s parent (``sitl_mock.fleet``); a package is
    named by its ``__init__``; ``from p import x`` counts as importing ``p.x`` when that is a
    module, else ``p``."""
    root = pkg.parent
    names = {".".join(p.relative_to(root).with_suffix("").parts).removesuffix(".__init__"): p
             for p in pkg.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in names.items():
        here = name if path.name == "__init__.py" else name.rpartition(".")[0]
        out: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
                bases = []
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = here.split(".")[: len(here.split(".")) - node.level + 1]
                    base = ".".join([*up, base] if base else up)
                targets = [base]
                bases = [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            subs = [b for b in bases if b in names]
            out |= set(subs) if subs and len(subs) == len(bases) else {t for t in targets if t in names}
        graph[name] = out - {name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every import cycle found by a depth-first walk (each as the modules along it)."""
    found, done, stack = [], set(), []

    def visit(m: str) -> None:
        if m in stack:
            found.append(stack[stack.index(m):] + [m])
            return
        if m in done:
            return
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            visit(n)
        stack.pop()
        done.add(m)

    for m in sorted(graph):
        visit(m)
    return found


def test_cycles_are_found(tmp_path):
    """The check below can fail: a type-only import back is a cycle too."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg import b\n")
    (pkg / "b.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.a import A\n")
    (pkg / "c.py").write_text("from . import a\n")
    assert cycles(import_graph(pkg)) == [["pkg.a", "pkg.b", "pkg.a"]]


def test_the_mock_has_no_import_cycle():
    """Issue 13: the mock autopilot's parts import one way (telemetry no longer imports back)."""
    assert cycles(import_graph(MOCK)) == []


def test_the_link_package_has_no_import_cycle():
    """The loop drives links through a Protocol of what it asks of them, so the loop and the
    connection do not import each other (not even for types)."""
    graph = import_graph(PKG)
    link = {m: {n for n in out if n.startswith("gcs_planner.link")} for m, out in graph.items()
            if m.startswith("gcs_planner.link")}
    assert cycles(link) == []

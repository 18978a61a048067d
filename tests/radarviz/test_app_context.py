"""Panels and layers on a small interface (issue 23 item 6): the app satisfies radarviz.context's
protocols, nothing but the entry points imports radarviz.app (TYPE_CHECKING imports counted), the app
side has no import circle, and no panel or layer reaches into another's attributes."""

from __future__ import annotations

import collections
import inspect
import re
import subprocess
import sys
from pathlib import Path

import grimp
import pytest
from fakes import FakeRunner, started_app

from radarviz.app import App
from radarviz.context import AppContext, LayerContext

REPO = Path(__file__).resolve().parents[2]
# the modules that start the app (what composes it is radarviz.app itself)
ENTRY_POINTS = {"radarviz.commands.serve", "radarviz.commands.export_demo", "radarviz.bench.app",
                "radarviz.bench.labelling", "radarviz.bench.memory"}
APP_SIDE = ("radarviz.app", "radarviz.app_session_tabs", "radarviz.panels", "radarviz.layers", "radarviz.context",
            "radarviz.events", "radarviz.playback")


@pytest.fixture(scope="module")
def app():
    a = started_app(FakeRunner, "fake.pt", n_frames=4, timeout_s=60)
    yield a
    a.stop()


@pytest.fixture(scope="module")
def graph():
    return grimp.build_graph("radarviz", "core", include_external_packages=False,
                             exclude_type_checking_imports=False, cache_dir=None)


def _members(proto: type) -> dict[str, object]:
    out: dict[str, object] = {}
    for klass in reversed(proto.__mro__):
        if klass is object or klass.__name__ in ("Protocol", "Generic"):
            continue
        out.update({k: v for k, v in vars(klass).items() if not k.startswith("_")})
    return out


@pytest.mark.parametrize("proto", [AppContext, LayerContext])
def test_app_has_every_member_of_the_protocol_with_the_same_parameters(app, proto):
    assert isinstance(app, proto)
    for name, member in _members(proto).items():
        got = inspect.getattr_static(App, name, None)
        if got is None:  # an instance attribute (server, pipeline, session, workers, events, layers, ground)
            assert hasattr(app, name), name
            continue
        if callable(member) and not isinstance(member, property):
            want = [(p.name, p.kind, p.default) for p in inspect.signature(member).parameters.values()]
            have = [(p.name, p.kind, p.default) for p in inspect.signature(got).parameters.values()]
            assert have == want, f"App.{name}{inspect.signature(got)} is not {proto.__name__}.{name}"
        else:
            assert isinstance(got, property) or not callable(got), name


@pytest.mark.slow
def test_mypy_accepts_the_app_as_the_protocols(tmp_path):
    """``ctx: AppContext = app`` type-checks (the static side of the test above)."""
    pytest.importorskip("mypy")
    check = tmp_path / "check_ctx.py"
    check.write_text("from radarviz.app import App\nfrom radarviz.context import AppContext, LayerContext\n\n\n"
                     "def f(app: App) -> tuple[AppContext, LayerContext]:\n    return app, app\n")
    r = subprocess.run([sys.executable, "-m", "mypy", "--follow-imports=silent", "--ignore-missing-imports",
                        "--no-error-summary", str(check)], cwd=REPO, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr


def test_only_the_entry_points_import_the_app(graph):
    importers = graph.find_modules_that_directly_import("radarviz.app")
    assert importers <= ENTRY_POINTS, sorted(importers - ENTRY_POINTS)


def _group(m: str) -> str:
    for p in ("radarviz.panels", "radarviz.layers"):
        if m == p or m.startswith(p + "."):
            return p
    return m


def _cycles(nodes: set[str], edges: dict[str, set[str]]) -> list[set[str]]:
    """Strongly connected components with more than one node (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[set[str]] = []
    for root in sorted(nodes):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = set()
                    while True:
                        x = stack.pop()
                        on.discard(x)
                        comp.add(x)
                        if x == v:
                            break
                    if len(comp) > 1:
                        out.append(comp)
            elif w not in index:
                index[w] = low[w] = len(index)
                stack.append(w)
                on.add(w)
                work.append((w, iter(sorted(edges[w]))))
            elif w in on:
                low[v] = min(low[v], index[w])
    return out


def test_cycle_finder_finds_a_circle():
    edges = collections.defaultdict(set, {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}})
    assert _cycles({"a", "b", "c", "d"}, edges) == [{"a", "b", "c"}]


@pytest.mark.parametrize("squash", [False, True], ids=["modules", "panels and layers as one node each"])
def test_no_import_circle_on_the_app_side(graph, squash):
    key = _group if squash else (lambda m: m)
    mods = {m for m in graph.modules if m.startswith("radarviz")}
    edges: dict[str, set[str]] = collections.defaultdict(set)
    for m in mods:
        for t in graph.find_modules_directly_imported_by(m):
            if t in mods and key(t) != key(m):
                edges[key(m)].add(key(t))
    nodes = {key(m) for m in mods}
    app_side = [c for c in _cycles(nodes, edges) if any(n.startswith(APP_SIDE) for n in c)]
    assert not app_side, app_side


# App's own attributes outside the protocol, and getattr(app, ...) probing for them
REACH = re.compile(r"\bapp\.(\w+_panel\b|layer\(|legend\b|sequence\b|shown\b|state\b|store\b|job_runner\b|"
                   r"timeline\b|ground\.flush|panels\b|_\w+)|getattr\((self\.)?app\s*,")


def test_no_panel_or_layer_reaches_into_another():
    """A panel or layer asks the app only through the protocol: no ``app.<x>_panel``, ``app.layer(...)``,
    ``app.legend``, ``app.sequence`` (``app.pipeline.seq`` is the protocol's), other App attributes or
    private names of the app."""
    found = []
    for folder in ("panels", "layers"):
        for p in sorted((REPO / "radarviz" / folder).glob("*.py")):
            for n, line in enumerate(p.read_text().splitlines(), 1):
                if REACH.search(line.split("#", 1)[0]):
                    found.append(f"{p.relative_to(REPO)}:{n}: {line.strip()}")
    assert not found, "\n".join(found)

"""The package's layers: every import of python/pbvr (those inside functions too) is parsed;
no module takes part in an import cycle, no private name crosses a module, and the lower
layers import nothing from the layers above them.

The layers, bottom to top (docs/CONVENTIONS.md, "The package's layers"):

1. errors, ``_core``, validation;
2. camera, transfer, clip, mesh, particles, field roles, memory, metrics, atomic writes,
   output, defaults;
3. io (a package of readers), surfaces, particle files, scene (plain data);
4. renderer, reuse, api, reference, plan (extent, resolve, inputs, executor), pipeline,
   progressive;
5. distributed;
6. the executor (it runs the strategies of the layers below, over ranks too);
7. viewer;
8. cli.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "python"

#: Each layer's modules (a package by its name: every module in it), bottom first.
LAYERS = [
    {"pbvr.errors", "pbvr._core", "pbvr.validation"},
    {"pbvr.camera", "pbvr.transfer", "pbvr.clip", "pbvr.mesh", "pbvr.particles", "pbvr.display",
     "pbvr.field_roles", "pbvr.memory", "pbvr.metrics", "pbvr.atomic", "pbvr.output",
     "pbvr.system",
     "pbvr.defaults"},
    {"pbvr.io", "pbvr.surfaces", "pbvr.surface_spec", "pbvr.particle_file", "pbvr.scene",
     "pbvr.foreign", "pbvr.annotate"},
    {"pbvr.renderer", "pbvr.reuse", "pbvr.api", "pbvr.reference", "pbvr.plan", "pbvr.pipeline",
     "pbvr.progressive"},
    {"pbvr.distributed"},
    {"pbvr.plan.executor"},
    {"pbvr.viewer"},
    {"pbvr.cli"},
]


def modules() -> dict:
    """Module name -> path of every module of the package."""
    out = {}
    for path in (ROOT / "pbvr").rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    out["pbvr._core"] = None  # the compiled core (an extension module: no imports of ours)
    return out


MODULES = modules()


def imports_of(name: str) -> list:
    """``(target module, imported names, line)`` of every import in module ``name``, those in
    functions too (``from X import y``: the submodule ``X.y`` where there is one)."""
    path = MODULES[name]
    if path is None:
        return []
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, (), node.lineno) for a in node.names if a.name.startswith("pbvr")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("pbvr"):
                continue
            names = tuple(a.name for a in node.names)
            subs = [f"{target}.{n}" for n in names if f"{target}.{n}" in MODULES]
            rest = tuple(n for n in names if f"{target}.{n}" not in MODULES)
            out += [(s, (), node.lineno) for s in subs]
            if rest or not subs:
                out.append((target, rest, node.lineno))
    return out


def graph() -> dict:
    return {m: {t for t, _, _ in imports_of(m) if t in MODULES and t != m} for m in MODULES}


def cycles(g: dict) -> list:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(g[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def layer_of(name: str) -> int | None:
    """The layer of module ``name``: that of the longest listed name it is or is inside."""
    best, at = None, -1
    for k, layer in enumerate(LAYERS):
        for m in layer:
            if (name == m or name.startswith(m + ".")) and len(m) > at:
                best, at = k, len(m)
    return best


def _where(name: str) -> str:
    return str(MODULES[name].relative_to(ROOT))


def test_every_module_has_a_layer():
    assert [m for m in MODULES if m != "pbvr" and layer_of(m) is None] == []


def test_no_import_cycle():
    found = cycles(graph())
    detail = "; ".join(" -> ".join(c) for c in found)
    assert not found, f"import cycles: {detail}"


def test_no_private_name_crosses_a_module():
    crossing = []
    for m in MODULES:
        for target, names, line in imports_of(m):
            private = [n for n in names if n.startswith("_") and not n.startswith("__")
                       and n != "_core"]
            if private and target != m:
                crossing.append(f"{_where(m)}:{line} {target} {private}")
    assert crossing == []


def test_no_layer_imports_from_above():
    upward = []
    for m in MODULES:
        mine = layer_of(m)
        if mine is None:
            continue
        for target, _, line in imports_of(m):
            theirs = layer_of(target)
            if theirs is not None and theirs > mine:
                upward.append(f"{_where(m)}:{line} imports {target}")
    assert upward == []


def test_the_checks_see_what_they_look_for():
    """The cycle finder, on a graph with a cycle and one without."""
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []
    assert layer_of("pbvr.io.vtu") == 2 and layer_of("pbvr.cli.render") == len(LAYERS) - 1
    # The parser finds imports inside functions.
    assert any(t == "pbvr.viewer" for t, _, _ in imports_of("pbvr")) or \
        any(t.startswith("pbvr.viewer") for t, _, _ in imports_of("pbvr"))


@pytest.mark.parametrize("name", ["pbvr.plan.extent", "pbvr.field_roles", "pbvr.scene"])
def test_the_plan_and_the_scene_stay_where_they_are(name):
    """The extent and the field roles import nothing above the mesh; the scene (plain data)
    nothing of the plan, the renderer or the front ends."""
    above = {"pbvr.api", "pbvr.pipeline", "pbvr.progressive", "pbvr.renderer",
             "pbvr.distributed", "pbvr.viewer", "pbvr.cli"}
    if name == "pbvr.scene":
        above |= {"pbvr.plan"}
    got = {t for t, _, _ in imports_of(name)}
    assert not {t for t in got if any(t == a or t.startswith(a + ".") for a in above)}

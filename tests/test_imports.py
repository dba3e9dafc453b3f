"""The package's import structure: no import loop, arrows point down, and function-local
imports in the offline rooms only for heavy or optional libraries.

Read from the source (ast), not by importing: a loop hidden in a function-local import
works at run time, which is exactly why it has to be caught here."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hil", "plant", "drivers", "profiles")
# rooms whose function-local imports must be of a heavy or optional library
OFFLINE_ROOMS = ("hil.analysis", "hil.io", "hil.commands", "hil.testing")
OFFLINE_EXEMPT = ("hil.io.mcap_log",)       # the logger, split separately
LOCAL_ALLOWED = ("matplotlib", "asammdf", "distributed", "threadpoolctl")   # heavy (plots only) / optional (the mf4, fleet extras)


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            name = ".".join(p.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = p
    return out


MODULES = _modules()


def _imports(path: Path):
    """(module-level, function-local) imports of a file: lists of (line, imported name),
    the name as written (``a.b`` for ``import a.b`` and ``from a.b import c``; ``a.b.c``
    as well when that is a module of ours)."""
    top, local = [], []
    tree = ast.parse(path.read_text(), str(path))

    def visit(node, depth):
        for child in ast.iter_child_nodes(node):
            inner = depth + isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                if isinstance(child, ast.Import):
                    names = [a.name for a in child.names]
                elif child.level == 0 and child.module:
                    names = [child.module] + [f"{child.module}.{a.name}" for a in child.names
                                              if f"{child.module}.{a.name}" in MODULES]
                else:
                    names = []
                (local if inner else top).extend((child.lineno, n) for n in names)
            visit(child, inner)
    visit(tree, 0)
    return top, local


IMPORTS = {m: _imports(p) for m, p in MODULES.items()}


def _ours(name: str) -> str | None:
    """The module of ours that an imported name refers to (a name inside one: its module)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _graph() -> dict[str, set[str]]:
    g = {}
    for m, (top, _) in IMPORTS.items():
        deps = {_ours(n) for _, n in top} - {None, m}
        # a package's own submodules importing it (``from drivers import faults``) is how
        # packages work, not a loop
        g[m] = {d for d in deps if not m.startswith(d + ".")}
    return g


def _loops(g: dict[str, set[str]]) -> list[str]:
    state: dict[str, int] = {}
    loops = []

    def dfs(u, stack):
        state[u] = 1
        stack.append(u)
        for v in sorted(g.get(u, ())):
            if state.get(v) == 1:
                loops.append(" -> ".join(stack[stack.index(v):] + [v]))
            elif v not in state:
                dfs(v, stack)
        stack.pop()
        state[u] = 2
    for m in sorted(g):
        if m not in state:
            dfs(m, [])
    return loops


def test_no_import_loop_among_module_level_imports():
    assert not _loops(_graph()), _loops(_graph())


# (importer prefix, imported prefixes it must not reach, even from inside a function)
FORBIDDEN = [
    ("plant", ("hil",)),
    ("drivers", ("hil",)),
    # the shipped profiles are data (and where they are): their package imports nothing of ours
    ("profiles", ("hil", "plant", "drivers")),
    # the schema, units and channels under a profile's loading (hil.profiles) and under an
    # FMU plant's mapping (hil.fmu), which hil.profiles puts together
    ("hil.config", ("hil.profiles", "hil.fmu", "hil.runtime", "hil.analysis", "hil.commands",
                    "hil.cli")),
    ("hil.fmu", ("hil.profiles", "hil.runtime", "hil.analysis", "hil.commands", "hil.cli")),
    ("hil.contract", ("hil.runtime", "hil.analysis", "hil.commands", "hil.cli")),
    ("hil.io", ("hil.analysis", "hil.commands", "hil.cli")),
    ("hil.analysis", ("hil.commands", "hil.cli")),
    # the child processes' supervisor sits beside the error type, under everything that
    # starts a process (the demo, the plugin's bench, the benchmarks, the entry point)
    ("hil.procs", ("hil.config", "hil.contract", "hil.runtime", "hil.io", "hil.live",
                   "hil.ecu", "hil.analysis", "hil.commands", "hil.testing", "hil.cli")),
]


@pytest.mark.parametrize("importer,forbidden", FORBIDDEN, ids=[f[0] for f in FORBIDDEN])
def test_arrows_point_down(importer, forbidden):
    bad = []
    for m, (top, local) in IMPORTS.items():
        if m != importer and not m.startswith(importer + "."):
            continue
        for line, n in top + local:
            if any(n == f or n.startswith(f + ".") for f in forbidden):
                bad.append(f"{MODULES[m].relative_to(ROOT)}:{line}: imports {n}")
    assert not bad, bad


def test_only_the_entry_point_reaches_the_commands():
    """A sub-command's module is a leaf under hil.cli: no library module (the plugin, the
    runtime, another room) imports one; what two of them share lives in the library."""
    bad = []
    for m, (top, local) in IMPORTS.items():
        if m == "hil.cli" or m == "hil.commands" or m.startswith("hil.commands."):
            continue
        for line, n in top + local:
            if n == "hil.commands" or n.startswith("hil.commands."):
                bad.append(f"{MODULES[m].relative_to(ROOT)}:{line}: imports {n}")
    assert not bad, bad


def test_every_sub_command_is_a_module_of_the_commands():
    """``hil``'s parser dispatches each sub-command to a function of hil.commands, and that
    function exists (read from the source: the parser's ``target=`` strings)."""
    targets = [c.value for c in ast.walk(ast.parse(MODULES["hil.cli"].read_text()))
               if isinstance(c, ast.keyword) and c.arg == "target" and isinstance(c.value, ast.Constant)]
    targets = [t.value for t in targets]
    assert len(targets) >= 14, targets
    bad = []
    for t in targets:
        mod, _, fn = t.partition(":")
        defs = ({d.name for d in ast.parse(MODULES[mod].read_text()).body
                 if isinstance(d, ast.FunctionDef)} if mod in MODULES else set())
        if not mod.startswith("hil.commands.") or fn not in defs:
            bad.append(t)
    assert not bad, bad
    outside = sorted(f"{MODULES[m].relative_to(ROOT)}:{d.lineno}: {d.name}"
                     for m in MODULES if not m.startswith("hil.commands")
                     for d in ast.parse(MODULES[m].read_text()).body
                     if isinstance(d, ast.FunctionDef) and d.name.startswith("cmd_"))
    assert not outside, outside


def test_offline_rooms_import_at_module_top():
    bad = []
    for m, (_, local) in IMPORTS.items():
        if not m.startswith(OFFLINE_ROOMS) or m.startswith(OFFLINE_EXEMPT):
            continue
        for line, n in local:
            if n.split(".")[0] not in LOCAL_ALLOWED:
                bad.append(f"{MODULES[m].relative_to(ROOT)}:{line}: function-local import of {n}")
    assert not bad, bad


def test_the_checks_see_a_hidden_loop(tmp_path):
    """The reader tells a function-local import from a module-level one, and the graph has
    the analysis order (replay below fit below diagnose below calibrate): the old layout's
    loop, replay importing calibrate, is found once that import is at module top."""
    src = tmp_path / "m.py"
    src.write_text("import json\n\n\ndef f():\n    from hil.analysis.calibrate import calibrate\n")
    assert _imports(src) == ([(1, "json")], [(5, "hil.analysis.calibrate")])
    g = _graph()
    assert "hil.analysis.replay" in g["hil.analysis.fit"]
    assert "hil.analysis.fit" in g["hil.analysis.diagnose"]
    assert "hil.analysis.diagnose" in g["hil.analysis.calibrate"]
    g["hil.analysis.replay"] = g["hil.analysis.replay"] | {"hil.analysis.calibrate"}
    assert any(loop.startswith("hil.analysis.calibrate -> hil.analysis.diagnose") or
               "hil.analysis.replay -> hil.analysis.calibrate" in loop for loop in _loops(g))

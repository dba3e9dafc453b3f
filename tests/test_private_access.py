"""No module reaches into another's private fields: an attribute ``x._name`` is read or
written only where ``_name`` belongs, i.e. ``x`` is ``self`` or ``cls``, or the module itself
defines ``_name`` (a method, a class attribute, an attribute it assigns on ``self``, a
module-level name). Read from the source (ast) of hil/, plant/ and drivers/.

What the check leaves is listed in :data:`ALLOWED`, each with its reason."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hil", "plant", "drivers")

# (file, attribute): why it may be reached from outside its own module
ALLOWED = {
    ("hil/io/mcap_log.py", "_exit"): "os._exit, the standard library's (a child after fork)",
    ("hil/procs.py", "_exit"): "os._exit, the standard library's",
    ("hil/io/mcap_read.py", "_stream"): "mcap's StreamReader keeps the stream it reads "
                                         "privately; the recovery needs the offset reached",
    ("hil/ecu/uds_server.py", "_sid"): "udsoncan's service classes carry their id only as _sid",
    ("plant/jit.py", "_locator_classes"): "numba's cache locators: the one way to put the "
                                          "cache beside an installed package (numba's own "
                                          "advice)",
    ("hil/testing/report.py", "_tmp_path_factory"): "pytest hands the session's "
                                                    "TempPathFactory to fixtures only; a "
                                                    "session hook has no fixture request",
    ("hil/testing/scenario.py", "_tmp_path_factory"): "the same, for a collected YAML item",
    ("hil/analysis/calibrate.py", "_cache"): "hil/analysis: left to the calibration split "
                                             "(issue 23), which reworks these objects",
    ("hil/analysis/tables_calibrate.py", "_apply"): "the same",
    ("hil/analysis/tables_calibrate.py", "_resid"): "the same",
    ("hil/analysis/tables_calibrate.py", "_osc"): "the same",
}
DUNDER_OK = ("__",)         # __class__, __dict__, ... are the language's, not a module's


def _own_names(tree: ast.AST) -> set[str]:
    """Every _name a module defines: functions and classes (at any depth), class-level
    assignments, ``self._x = ...`` / ``cls._x = ...`` anywhere, module-level names."""
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                for sub in ast.walk(t):
                    if isinstance(sub, ast.Name):
                        out.add(sub.id)
                    elif isinstance(sub, ast.Attribute):
                        out.add(sub.attr)
        elif isinstance(node, ast.arg):
            out.add(node.arg)
    slots = [n for n in ast.walk(tree) if isinstance(n, ast.Assign)
             and any(isinstance(t, ast.Name) and t.id == "__slots__" for t in n.targets)]
    for s in slots:
        for c in ast.walk(s.value):
            if isinstance(c, ast.Constant) and isinstance(c.value, str):
                out.add(c.value)
    return out


def private_reaches(path: Path) -> list[tuple[int, str, str]]:
    """(line, expression, attribute) of each ``x._name`` in ``path`` where ``x`` is not
    self or cls and the module does not define ``_name`` itself."""
    tree = ast.parse(path.read_text(), str(path))
    own = _own_names(tree)
    out = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute):
            continue
        a = node.attr
        if not a.startswith("_") or a.startswith(DUNDER_OK) or a in own:
            continue
        if isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
            continue
        out.append((node.lineno, ast.unparse(node), a))
    return out


def _all() -> list[str]:
    bad = []
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            rel = str(p.relative_to(ROOT))
            for line, expr, attr in private_reaches(p):
                if (rel, attr) not in ALLOWED:
                    bad.append(f"{rel}:{line}: {expr}")
    return bad


def test_no_module_reaches_into_another_s_private_fields():
    bad = _all()
    assert not bad, "\n".join(bad)


def test_the_check_sees_a_reach_and_lets_a_module_s_own_names_pass(tmp_path):
    """A module's own private names (its class's method called on another instance, an
    attribute it assigns) pass; another module's (``br._chan_vals``, ``ctl._waiting``, as
    the control path and the bridge once read each other's) do not."""
    src = tmp_path / "m.py"
    src.write_text(
        "class A:\n"
        "    def __init__(self):\n"
        "        self._mine = 1\n"
        "    def _helper(self):\n"
        "        return 2\n"
        "def f(a, other, br, ctl):\n"
        "    a._helper(); other._mine\n"
        "    x = br._chan_vals\n"
        "    return ctl._waiting, a.__class__\n")
    got = private_reaches(src)
    assert [(e, a) for _, e, a in got] == [("br._chan_vals", "_chan_vals"),
                                           ("ctl._waiting", "_waiting")]


def test_every_allowed_reach_is_still_there():
    """An allow-list entry whose reach is gone is stale: it would hide a new one."""
    seen = set()
    for rel, attr in ALLOWED:
        seen |= {(rel, a) for _, _, a in private_reaches(ROOT / rel) if a == attr}
    assert seen == set(ALLOWED), sorted(set(ALLOWED) - seen)

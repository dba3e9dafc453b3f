"""``hil test SCENARIO.hil.yaml [PYTEST ARGS]``: a scenario (hil.testing.scenario) run by
pytest with the ``hil_bench`` plugin; pytest's exit code."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from hil.errors import HilError
from hil.testing.scenario import load_scenario


def cmd_test(args) -> int:
    """``hil test SCENARIO.hil.yaml [PYTEST ARGS]``: pytest on the scenario with the plugin;
    pytest's exit code (0 passed, 1 failed, ...)."""
    p = Path(args.scenario)
    if not p.is_file():
        raise HilError(f"{p}: -: no such scenario file")
    if not p.name.endswith(".hil.yaml"):
        raise HilError(f"{p}: -: a scenario file is named *.hil.yaml")
    # a broken scenario is one line here, not a pytest error: checked against the bench the
    # options give, as the plugin's collection checks it
    load_scenario(p, **_bench_options(args.pytest_args))
    # pytest loads the plugin by its entry point; with autoloading off, name it
    extra = ["-p", "hil"] if os.environ.get("PYTEST_DISABLE_PLUGIN_AUTOLOAD") else []
    return int(pytest.main([str(p), *extra, *args.pytest_args]))


def _bench_options(argv) -> dict:
    """``--hil-profile``, ``--hil-ecu`` and ``--hil-ecu-arg`` among pytest's arguments (as
    ``--opt VALUE`` or ``--opt=VALUE``), as :func:`load_scenario` takes them."""
    out = {"profile": None, "ecu": None, "ecu_args": [], "ecu_cmd": None}
    keys = {"--hil-profile": "profile", "--hil-ecu": "ecu", "--hil-ecu-arg": "ecu_args",
            "--hil-ecu-cmd": "ecu_cmd"}
    argv = list(argv)
    i = 0
    while i < len(argv):
        a, val = argv[i], None
        opt, eq, v = a.partition("=")
        if opt in keys:
            if eq:
                val = v
            elif i + 1 < len(argv):
                val = argv[i + 1]
                i += 1
        if val is not None:
            if keys[opt] == "ecu_args":
                out["ecu_args"].append(val)
            else:
                out[keys[opt]] = val
        i += 1
    return out

"""The rigs that assemble components into a plant.

``RIGS`` maps a rig's name to the module of its spec (numba-free). That module's ``MODEL`` is
the rig's :class:`plant.rig.RigModel`: the spec, with the compiled step imported (and
compiled, or loaded from numba's cache) on first use. ``get_spec(name)`` returns the
:class:`plant.rig.RigSpec` (names, parameters, channels, effects, validate) and compiles
nothing; ``get_rig(name)`` returns the model.
"""

from __future__ import annotations

import importlib

from plant.rig import RigModel, RigSpec

RIGS = {
    "forklift": "plant.rigs.forklift_spec",
    "wheel_loader": "plant.rigs.wheel_loader_spec",
}


def get_rig(name: str) -> RigModel:
    try:
        module = RIGS[name]
    except KeyError:
        raise KeyError(f"unknown rig '{name}' (known: {', '.join(sorted(RIGS))})") from None
    return importlib.import_module(module).MODEL


def get_spec(name: str) -> RigSpec:
    return get_rig(name).spec

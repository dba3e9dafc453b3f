"""The rig profiles shipped with the package, as data: ``forklift.yaml``,
``wheel_loader.yaml``, ``crane.yaml`` (crane-fmu's FMU) and the same rigs on an ECU team's DBC
(``forklift_ecu``, ``forklift_fd``, ``wheel_loader_j1939``), the sensor and ADC types
``sensors.yaml``, the DBC built from each profile (``NAME.dbc``, the ECU team's contract,
regenerated with ``hil dbc --profile NAME -o profiles/NAME.dbc``), and the diagnostic
descriptions a profile's ``diagnostics:`` names (``NAME_diag.yaml``, docs/diagnostics.md).

Installed as package data with ``pip install .``; the one piece of code here says where the
files are (:data:`PROFILE_DIR`, through ``importlib.resources``, so a bare profile name,
``--profile forklift``, works from any directory) and which are rig profiles
(:func:`shipped_profiles`). It imports nothing of the project's.
"""

import importlib.resources
from pathlib import Path

# a wheel installs the profiles as files, so the resource folder is a real directory
PROFILE_DIR = Path(str(importlib.resources.files(__name__)))


def shipped_profiles() -> list[str]:
    """The names of the shipped rig profiles: every YAML there but the sensor types
    (``sensors.yaml``) and the diagnostic descriptions (``NAME_diag.yaml``)."""
    return sorted(p.stem for p in PROFILE_DIR.glob("*.yaml")
                  if p.stem != "sensors" and not p.stem.endswith("_diag"))

"""The rig profiles shipped with the package: ``forklift.yaml``, ``wheel_loader.yaml``, the
sensor and ADC types ``sensors.yaml``, the DBC built from each profile (``NAME.dbc``, the
ECU team's contract, regenerated with ``hil dbc --profile NAME -o NAME.dbc``), and the
diagnostic descriptions a profile's ``diagnostics:`` names (``NAME_diag.yaml``,
docs/diagnostics.md).

Data only. They are package data, installed with ``pip install .`` and found through
``importlib.resources`` (:data:`PROFILE_DIR`), so a bare profile name
(``--profile forklift``) works from any directory.
"""

import importlib.resources
from pathlib import Path

# a wheel installs the profiles as files, so the resource folder is a real directory
PROFILE_DIR = Path(str(importlib.resources.files(__name__)))


def shipped_profiles() -> list[str]:
    """The names of the shipped rig profiles: every YAML here but the sensor types
    (``sensors.yaml``) and the diagnostic descriptions (``NAME_diag.yaml``)."""
    return sorted(p.stem for p in PROFILE_DIR.glob("*.yaml")
                  if p.stem != "sensors" and not p.stem.endswith("_diag"))

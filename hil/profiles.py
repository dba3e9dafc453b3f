"""Where the shipped rig profiles are: the top-level data package ``profiles`` (beside
``hil``, ``plant`` and ``drivers``; its files are package data, installed with
``pip install .``), found through ``importlib.resources`` (:data:`PROFILE_DIR`), so a bare
profile name (``--profile forklift``) works from any directory; and which of its YAML files
are rig profiles (:func:`shipped_profiles`).
"""

import importlib.resources
from pathlib import Path

import profiles

# a wheel installs the profiles as files, so the resource folder is a real directory
PROFILE_DIR = Path(str(importlib.resources.files(profiles)))


def shipped_profiles() -> list[str]:
    """The names of the shipped rig profiles: every YAML there but the sensor types
    (``sensors.yaml``) and the diagnostic descriptions (``NAME_diag.yaml``)."""
    return sorted(p.stem for p in PROFILE_DIR.glob("*.yaml")
                  if p.stem != "sensors" and not p.stem.endswith("_diag"))

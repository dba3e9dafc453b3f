"""``hil fmu info FILE`` and ``hil fmu export --profile P -o F.fmu`` (docs/fmu.md).

``info`` prints an FMU's variables (causality, variability, type, unit and its SI
dimension, start, min, max); with ``--profile`` also how that profile binds them. A broken
or truncated .fmu, or a modelDescription that does not fit the profile's mapping, is one
line ``hil: FILE: PLACE: PROBLEM`` and exit 2 (hil.fmu.description, hil.fmu.mapping).
"""

from __future__ import annotations

from pathlib import Path

from hil.profiles import load_profile
from hil.errors import HilError
from hil.fmu.description import info_lines, read
from hil.fmu.export import export_rig
from hil.fmu.mapping import mapping_lines


def cmd_info(args) -> int:
    d = read(args.file)
    for line in info_lines(d):
        print(line)
    if args.profile:
        prof = load_profile(args.profile)
        lines = mapping_lines(prof.model)
        if not lines:
            raise HilError(f"{prof.path}: plant: the profile's plant is the rig "
                           f"'{prof.model.name}', not an FMU")
        if Path(prof.model.fmu.path).resolve() != Path(args.file).resolve():
            raise HilError(f"{prof.path}: plant.fmu: the profile's FMU is "
                           f"{prof.model.fmu.path}, not {args.file}")
        for line in lines:
            print(line)
    return 0


def cmd_export(args) -> int:
    """The profile's rig as an FMI 2.0 co-simulation FMU (hil.fmu.export)."""
    out = export_rig(load_profile(args.profile), args.output, fmi=getattr(args, "fmi", "2"))
    print(f"hil fmu export: {out}")
    return 0

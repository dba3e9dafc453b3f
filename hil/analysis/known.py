"""Effects the profile already switches on, as calibration candidates: their parameters
re-fitted, bounded by what is physical, and reported as the change from the profile's value.

Worn seals raise a cylinder friction the profile already has; a candidate list of only the
effects the profile has off can then name only some other effect. A re-fit candidate
(``kind = "refit"``) is the effect the profile has on, with the parameters of its fit table
(hil.analysis.fit.PLANT_SPECS) free, started at the profile's values. Its fit range is the
table's (decades wide, so that the data, not the range, set the value), widened to hold the
profile's value, and clipped to the catalogue's declared bounds (plant.effects: a friction
force, a leakage coefficient, a modulus are not negative), which is what "physical" means
here: the re-fit may find any value the effect's law allows, not only one near the profile.

Parameters of the effect the fit table does not free (a Stribeck hump, a regularisation
velocity) keep the profile's values, and the written profile keeps them.
"""

from __future__ import annotations

import math

from hil.analysis import fit as ft
from plant import sensor_effects as se

KIND = "refit"


def refit_candidates(profile, done: set) -> list[ft.Candidate]:
    """One re-fit candidate per effect the profile switches on (and the fit table knows),
    not already selected in an earlier round (``done``)."""
    model = profile.model
    vals = profile.values
    out = []
    for e in profile.enabled_effects():
        if e in se.SENSOR_EFFECTS or e not in ft.PLANT_SPECS or e in done:
            continue
        params = []
        for pname, lo, hi, log, _probe in ft.PLANT_SPECS[e]["params"]:
            full = f"effects.{e}.{pname}"
            if full not in model.params:
                continue
            decl = model.params.get(full)
            v = float(vals.get(full, decl.default if decl.default is not None else lo))
            if math.isfinite(decl.min):
                lo = max(lo, decl.min)
            if math.isfinite(decl.max):
                hi = min(hi, decl.max)
            if log:
                lo = max(lo, 1e-300)
            if v > 0 or not log:
                lo, hi = min(lo, v), max(hi, v)
            # a log parameter the profile leaves at 0 (no Coulomb part) starts at its bound
            start = v if (v > 0 or not log) else lo
            params.append(ft.FitParam(full, lo, hi, log, start, decl.unit))
        if params:
            out.append(ft.Candidate(e, params, strength_exp=ft.PLANT_SPECS[e]["strength_exp"],
                                    grid_step=ft.PLANT_SPECS[e].get("grid_step", 1.0),
                                    kind=KIND))
    return out


def changes(result, profile) -> dict:
    """For a selected re-fit: {param: {profile_value, value, change}} (change relative to
    the profile's value; None where the profile's value is 0)."""
    out = {}
    for fp in result.candidate.params:
        old = float(profile.values.get(fp.name, 0.0))
        new = float(result.values[fp.name])
        out[fp.name.removeprefix("effects.")] = {
            "profile_value": old, "value": new,
            "change": (new / old - 1.0) if old != 0.0 else None}
    return out

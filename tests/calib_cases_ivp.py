"""Cases on the independent forklift generator (tests/calib_gen_ivp.py): eleven sessions,
each with one hidden effect written in the generator's own law, or none.

The magnitudes are those of tests/calib_cases.py's strong cases (beyond the sensors'
tolerance on at least one channel). The truth checked is the catalogue parameter the
generator's law is built around; its law differs (power-law leakage, arctan friction sign,
pressure-dependent air modulus), so the expected agreement is looser than on our own
generator: 25 %.
"""

from __future__ import annotations

import time

from tests import calib_cases as cc
from tests.calib_cases import _on

# (case id, effect or None, secret, {param: true value}). i_vd's drift opens a cylinder
# leakage from zero, which the catalogue's viscosity_drift (scaling the leakages the model
# has) cannot produce; i_vd2's grows the pump's own leakage by another law than ours.
IVP_CASES = [
    ("i_ctrl1", None, {}, {}),
    ("i_ctrl2", None, {}, {}),
    ("i_cf", "cylinder_friction", _on("cylinder_friction", Fc=2500.0, b=4000.0), {"Fc": 2500.0}),
    ("i_pl", "pump_leakage", _on("pump_leakage", K=1e-12), {"K": 1e-12}),
    ("i_cl", "cylinder_leakage", _on("cylinder_leakage", K=6e-13), {"K": 6e-13}),
    ("i_fc", "fluid_compliance", _on("fluid_compliance", E_extra=4e8), {"E_extra": 4e8}),
    ("i_so", "sensor_offset", _on("sensor_offset", **{"p_cyl.offset": 20e5, "p_cyl.gain": 1.0}),
     {"p_cyl.offset": 20e5}),
    ("i_sl", "sensor_lag", _on("sensor_lag", **{"x_fork.tau": 0.1}), {"x_fork.tau": 0.1}),
    ("i_cf_lo", "cylinder_friction", _on("cylinder_friction", Fc=800.0, b=1500.0), {"Fc": 800.0}),
    ("i_vd", "viscosity_drift", _on("viscosity_drift", K=6e-13, r=1.0, tau=8.0), {}),
    # the pump's own volumetric loss growing by the generator's law, x(1 + r(1 - exp(-t/tau)))
    ("i_vd2", "viscosity_drift", _on("viscosity_drift", r=1.0, tau=6.0, vol=1.0), {}),
]
SEEDS = {"i_ctrl1": 3, "i_ctrl2": 29}


def run_ivp_case(tmp_path, cid, effect, secret, *, seed=None, commands=None, fs=500.0):
    """Generate a session with the independent model (secret) and calibrate it against the
    forklift profile without ``effect``. Returns (report, generator result)."""
    from hil.analysis.calibrate import calibrate
    from hil.profiles import load_profile
    from tests.calib_gen_ivp import generate
    plant_effect = effect if effect and not effect.startswith("sensor_") else None
    pp = cc.profile_without("forklift", plant_effect, tmp_path)
    prof = load_profile(pp)
    if commands is None:
        commands = cc.forklift_commands()
    path = tmp_path / f"{cid}.csv"
    gen = generate(prof, commands, fs, path, secret=secret,
                   seed=SEEDS.get(cid, 11) if seed is None else seed)
    t0 = time.perf_counter()
    rep = calibrate(path, str(pp), tmp_path / f"out_{cid}", progress=lambda m: None,
                    plots=False)
    cc.record("ivp", cid, effect, rep, time.perf_counter() - t0)
    return rep, gen

"""Replay a recorded session to the plant: the recorded commands drive the compiled plant in
fast mode, with the session's conditions applied, and each measured channel is compared with
the model (Rudzki indices + fit %, hil.analysis.metrics). This residual is where calibration
starts; :func:`simulate_session` is the reusable core (``overrides``: SI parameter values on
top of the profile's).

Sensor effects: a profile written by ``hil calibrate`` may carry per-channel sensor effects
in a top-level ``sensor_effects:`` section (for a rig that does not declare them);
:func:`read_sensor_effects` reads it (calibration reads it here too, so this module sits
below hil.analysis.fit and hil.analysis.calibrate) and the replay applies them to the
model's channels.

Timing convention (the same as McapLogger.log_plant and the CSV export): row k of a session
holds the commands applied from ``t[k]`` to ``t[k+1]`` and the measurements at ``t[k]``. The
plant starts from the rig's initial state (``init(p)``, conditions included) at ``t[0]``;
the model value at ``t[k]`` is the plant output after integrating rows ``0..k-1``, so the
model has no value at ``t[0]`` (NaN, left out of the indices).

Step: the session's sample interval T is split into ``n_sub = ceil(T / profile.dt)``
sub-steps of ``T / n_sub`` (equal to ``profile.dt`` when T is a multiple of it, never
larger). A session whose intervals vary by more than 1 % is resampled (commands held) on a
uniform grid of its median interval and the model interpolated back at the sample times.

Faults: samples inside a fault of the session (a driver's detection on volts: open wire,
over range, stuck) are left out of that channel's indices; ``faults`` in the result lists
them with the number of samples excluded.
"""

from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hil.analysis.metrics import indices
from hil.config.channels import build_channels
from hil.config.units import from_si
from hil.errors import HilError
from hil.io.checks import check_session
from hil.io.session import Session
from hil.io.session_csv import DISPLAY_UNITS, signal_units
from plant import sensor_effects as se
from plant import sensor_kernels as sk


def _steps(T: float, dt: float) -> tuple[int, float]:
    n = max(1, int(math.ceil(T / dt * (1.0 - 1e-9))))
    return n, T / n


# A session whose measured start lies this far from the profile's init.x0 starts the plant
# at the measured position. The margin is far above the transducers' accuracy and any sensor
# offset calibration should find (a few mm), so an offset is not absorbed into the state.
START_MISMATCH_M = 0.02


def effective_conditions(session: Session, profile) -> dict:
    """The session's conditions, plus its initial position when it gives none.

    A rig with an ``init.x0`` parameter starts at rest there (pressures in equilibrium with
    the load). A recording seldom starts where the profile's ``init.x0`` says, so when the
    sidecar does not set ``init.x0`` and the session's position channel (the rig's one
    channel in metres) starts more than START_MISMATCH_M away from it, the plant starts at
    the measured position (median of the first five finite samples)."""
    conds = dict(session.conditions or {})
    model = profile.model
    if "init.x0" in conds or "init.x0" not in model.params:
        return conds
    pos = [c for c in model.channels if model.channel_units.get(c) == "m"]
    if len(pos) != 1 or pos[0] not in session.measurements:
        return conds
    y = np.asarray(session.measurements[pos[0]], dtype=float)
    first = y[np.isfinite(y)][:5]
    x0 = profile.values.get("init.x0", model.params.get("init.x0").default or 0.0)
    if first.size and abs(float(np.median(first)) - x0) > START_MISMATCH_M:
        conds["init.x0"] = {"value": float(np.median(first)), "unit": "m"}
    return conds


def session_inputs(session: Session, profile) -> np.ndarray:
    """The input table U (rows = samples, columns = the rig's inputs, SI)."""
    model = profile.model
    cols = []
    for name in model.inputs:
        if name not in session.commands:
            raise HilError(f"{session.source or session.name}: -: missing command '{name}'")
        cols.append(np.asarray(session.commands[name], dtype=float))
    U = np.ascontiguousarray(np.column_stack(cols)) if cols else np.zeros((len(session.t), 0))
    if not np.all(np.isfinite(U)):
        k = int(np.argwhere(~np.isfinite(U))[0][0])
        raise HilError(f"{session.source or session.name}: sample {k}: a command is not finite")
    return U


def simulate_session(session: Session, profile, overrides: dict | None = None,
                     outputs=None, conditioned: bool = False) -> dict[str, np.ndarray]:
    """Model outputs at the session's sample times: {name: array like session.t}.

    ``profile``: the rig profile (the session's conditions are applied unless
    ``conditioned=True`` says they already are); ``overrides``: SI parameter values on top
    (calibration); ``outputs``: which outputs (default: the measured channels present)."""
    prof = profile if conditioned else profile.with_conditions(
        effective_conditions(session, profile),
        source=f"{session.source or session.name} (sidecar conditions)")
    model = prof.model
    names = list(outputs) if outputs is not None else [c for c in model.channels if c in session.measurements]
    t = np.asarray(session.t, dtype=float)
    U = session_inputs(session, prof)
    n = t.size
    if n < 2:
        raise HilError(f"{session.source or session.name}: -: a session needs at least 2 samples")
    d = np.diff(t)
    T = float(np.median(d))
    uniform = bool(np.max(np.abs(d - T)) <= 0.01 * T)
    n_sub, h = _steps(T, prof.dt)
    plant = prof.make_plant(overrides, dt=h)
    if uniform:
        Y = plant.run(U[:-1], n_sub)                  # Y[k] = output at t[k+1]
        Ym = np.full((n, Y.shape[1]), np.nan)
        Ym[1:] = Y
    else:
        tg = t[0] + T * np.arange(int(math.floor((t[-1] - t[0]) / T)) + 2)
        idx = np.clip(np.searchsorted(t, tg, side="right") - 1, 0, n - 1)
        Y = plant.run(np.ascontiguousarray(U[idx[:-1]]), n_sub)   # Y[k] = output at tg[k+1]
        Ym = np.full((n, Y.shape[1]), np.nan)
        for j in range(Y.shape[1]):
            Ym[:, j] = np.interp(t, tg[1:], Y[:, j], left=np.nan, right=np.nan)
        Ym[0] = np.nan
    out = {}
    for name in names:
        try:
            j = model.output_index(name)
        except ValueError:
            raise HilError(f"{session.source or session.name}: -: rig '{model.name}' has no output '{name}'") from None
        out[name] = Ym[:, j].copy()
    return out


def fault_mask(session: Session, channel: str) -> np.ndarray:
    """True on the samples of ``channel`` that a fault of the session invalidates."""
    t = np.asarray(session.t)
    m = np.zeros(t.shape, dtype=bool)
    for f in session.faults:
        if f.get("channel") != channel:
            continue
        if "i_start" in f and "i_end" in f:
            m[int(f["i_start"]):int(f["i_end"])] = True
        else:
            m |= (t >= float(f["t_start"]) - 1e-12) & (t <= float(f["t_end"]) + 1e-12)
    return m


def rel_floors(profile, session: Session) -> dict[str, float]:
    """Floor of |measured| for the relative error: the sensor's accuracy when its driver
    states one, else 1 % of the channel's largest |value|."""
    floors = {}
    try:
        chans = build_channels(profile)
    except HilError:                  # a channels section the drivers refuse: 1 % floors below
        chans = {}
    for name, y in session.measurements.items():
        acc = getattr(chans.get(name), "accuracy", None)
        if acc is not None and math.isfinite(float(acc)) and float(acc) > 0:
            floors[name] = float(acc)
        else:
            big = np.nanmax(np.abs(y)) if np.any(np.isfinite(y)) else 0.0
            floors[name] = 0.01 * float(big)
    return floors


@dataclass
class ReplayResult:
    session: str
    profile: str
    t: np.ndarray
    measured: dict
    model: dict
    metrics: dict
    faults: list
    units: dict = field(default_factory=dict)
    wall_s: float = 0.0
    rtf: float = 0.0
    files: list = field(default_factory=list)

    def as_json(self) -> dict:
        def clean(d):
            return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}
        return {"session": self.session, "profile": self.profile,
                "channels": {c: clean({k: m[k] for k in ("mae", "mean_rel", "k_ps", "fit_pct")})
                             for c, m in self.metrics.items()},
                "faults": [{k: f[k] for k in ("channel", "code", "t_start", "t_end")} |
                           {"samples_excluded": f.get("samples_excluded", 0)} for f in self.faults],
                "samples": {c: m.get("n", 0) for c, m in self.metrics.items()},
                "rel_floor": {c: m.get("rel_floor") for c, m in self.metrics.items()},
                "units": self.units, "duration_s": float(self.t[-1] - self.t[0]),
                "wall_s": self.wall_s, "rtf": self.rtf}


def read_sensor_effects(profile):
    """Sensor effects of a rig that does not declare them: from the profile's top-level
    ``sensor_effects:`` section (same entry format as ``effects:``; checked at load,
    ``Profile.sensor_effects``), into profile.values. ``hil calibrate`` writes that section;
    replay and calibration both read it here."""
    model = profile.model
    if se.rig_declares_sensor_effects(model.params, tuple(model.channels)):
        return profile
    if not profile.sensor_effects:
        return profile
    new = copy.copy(profile)
    new.values = {**profile.values, **profile.sensor_effects}
    return new


def apply_profile_sensor_effects(model_out: dict, session: Session, profile) -> dict:
    """Apply the profile's per-channel sensor effects (``sensor_lag``, ``sensor_offset``;
    plant/sensor_effects.py) to the model's channel series, so that a profile written by
    ``hil calibrate`` replays as it was fitted. With no sensor effect on, the series are
    returned unchanged."""
    sprof = read_sensor_effects(profile)
    if not any(sprof.values.get(f"effects.{e}.on", 0.0) > 0.5 for e in se.SENSOR_EFFECTS):
        return model_out
    chans = tuple(profile.model.channels)
    s = se.sensor_vector(sprof.values, chans)
    n = len(session.t)
    Y = np.column_stack([model_out.get(c, np.zeros(n)) for c in chans])
    first = 1 if n and not np.isfinite(Y[0]).all() else 0   # row 0 has no model output yet
    Y[first:] = sk.apply_sensor_effects(np.ascontiguousarray(Y[first:]), session.sample_interval(), s)
    return {c: (Y[:, chans.index(c)].copy() if c in chans else v) for c, v in model_out.items()}


def replay_to_plant(session: Session, profile, out_dir=None, overrides: dict | None = None,
                    plots: bool = True) -> ReplayResult:
    """Replay ``session`` to the plant; with ``out_dir`` write replay.json, replay.md and a
    PNG per channel (measured vs model, residual)."""
    check_session(session, profile)
    # load the compiled step first (numba's on-disk cache), so that wall_s / rtf are the
    # simulation alone
    profile.make_plant(overrides).run(np.asarray(session_inputs(session, profile)[:1]), 1)
    t0 = time.perf_counter()
    model_out = simulate_session(session, profile, overrides)
    model_out = apply_profile_sensor_effects(model_out, session, profile)
    wall = time.perf_counter() - t0
    floors = rel_floors(profile, session)
    units = {**signal_units(profile), **{k: v for k, v in session.units.items() if v}}
    metrics, faults = {}, []
    for f in session.faults:
        ff = dict(f)
        ff["samples_excluded"] = int(fault_mask(Session(session.name, session.t, {}, {}, faults=[f]),
                                                f["channel"]).sum())
        faults.append(ff)
    for ch, ym in model_out.items():
        y = np.array(session.measurements[ch], dtype=float)
        y[fault_mask(session, ch)] = np.nan
        m = indices(y, ym, rel_floor=floors.get(ch, 0.0))
        m["rel_floor"] = floors.get(ch, 0.0)
        metrics[ch] = m
    dur = float(session.t[-1] - session.t[0])
    res = ReplayResult(session=session.name, profile=getattr(profile, "name", str(profile)),
                       t=np.asarray(session.t), measured=dict(session.measurements), model=model_out,
                       metrics=metrics, faults=faults, units={c: units.get(c, "") for c in model_out},
                       wall_s=wall, rtf=dur / wall if wall > 0 else math.inf)
    if out_dir is not None:
        write_outputs(res, session, Path(out_dir), plots=plots)
    return res


def write_outputs(res: ReplayResult, session: Session, out: Path, plots: bool = True) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    files = []
    j = out / "replay.json"
    j.write_text(json.dumps(res.as_json(), indent=2))
    files.append(j)
    if plots:
        files += _plots(res, session, out)
    md = out / "replay.md"
    lines = [f"# Replay of `{res.session}` to the plant (`{res.profile}`)", "",
             f"Source: `{session.source}`; {len(res.t)} samples over {float(res.t[-1] - res.t[0]):.3f} s; "
             f"replayed in {res.wall_s:.3f} s ({res.rtf:.0f}x real time).", "",
             "Rudzki 2025 indices (SI units): mean absolute error, mean relative error "
             "(samples with |measured| above the floor), k_ps (correlation), fit % "
             "= 100 (1 - ||y - y_model|| / ||y - mean y||).", "",
             "| channel | unit | mae | mean_rel | k_ps | fit % | samples | rel floor |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for c, m in res.metrics.items():
        lines.append(f"| {c} | {res.units.get(c, '')} | {m['mae']:.4g} | {m['mean_rel']:.4g} | "
                     f"{m['k_ps']:.6f} | {m['fit_pct']:.3f} | {m['n']} | {m['rel_floor']:.3g} |")
    lines += ["", "## Faults (samples left out of the indices)", ""]
    if res.faults:
        lines += ["| channel | code | t_start s | t_end s | samples |", "|---|---|---:|---:|---:|"]
        for f in res.faults:
            lines.append(f"| {f['channel']} | {f['code']} | {f['t_start']:.4f} | {f['t_end']:.4f} | "
                         f"{f.get('samples_excluded', 0)} |")
    else:
        lines.append("none")
    if plots:
        lines += ["", "## Plots", ""] + [f"![{c}]({c}.png)" for c in res.metrics]
    md.write_text("\n".join(lines) + "\n")
    files.append(md)
    res.files = [str(f) for f in files]
    return files


def _plots(res: ReplayResult, session: Session, out: Path) -> list[Path]:
    import matplotlib          # heavy: imported only when plots are asked for
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    files = []
    for c, ym_si in res.model.items():
        si = res.units.get(c, "")
        u = DISPLAY_UNITS.get(si, si)           # people read bar, mm, rpm
        try:
            conv = (lambda a, u=u: np.asarray(from_si(np.asarray(a, dtype=float), u))) if u else (lambda a: np.asarray(a, dtype=float))
            conv(1.0)
        except Exception:
            u, conv = si, (lambda a: np.asarray(a, dtype=float))
        y = conv(res.measured[c])
        ym = conv(ym_si)
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True,
                                     gridspec_kw={"height_ratios": [2, 1]})
        a1.plot(res.t, y, lw=1.0, label="measured")
        a1.plot(res.t, ym, lw=1.0, ls="--", label="model")
        bad = fault_mask(session, c)
        if bad.any():
            a1.fill_between(res.t, np.nanmin(y), np.nanmax(y), where=bad, color="red", alpha=0.15,
                            label="fault (excluded)")
        a1.set_ylabel(f"{c} [{u}]")
        m = res.metrics[c]
        mae = float(conv(m["mae"]) - conv(0.0)) if math.isfinite(m["mae"]) else math.nan
        a1.set_title(f"{res.session}: {c}   fit {m['fit_pct']:.2f} %, mae {mae:.3g} {u}, k_ps {m['k_ps']:.4f}")
        a1.legend(loc="best", fontsize=8)
        a2.plot(res.t, y - ym, lw=0.8, color="k")
        a2.set_ylabel(f"residual [{u}]")
        a2.set_xlabel("t [s]")
        a2.grid(alpha=0.3)
        a1.grid(alpha=0.3)
        fig.tight_layout()
        p = out / f"{c}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        files.append(p)
    return files

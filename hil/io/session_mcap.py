"""A session from our own MCAP log: the ``/plant/state`` topic (McapLogger.log_plant).

Each ``/plant/state`` message holds the commands applied from its time on (``inputs``) and
the measured channels at that time (``channels``), SI, keyed by the rig's names: exactly a
session row. The profile name and the run's conditions come from the ``hil`` and ``session``
metadata. A log cut off by a crash is recovered (hil.io.mcap_read) and the session says so in
``meta["recovery"]``. A log without ``/plant/state`` (e.g. a bus-side recording) is refused
with one line; record it as a CAN trace instead.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from hil.errors import HilError
from hil.io.mcap_read import McapLog, read_mcap
from hil.io.session import Session
from hil.io.session_csv import signal_units

TOPIC = "/plant/state"
FLAT_TOPIC = "plant"      # the bridge's per-cycle record: {k, state, <inputs>, <outputs>} after the step


def load_mcap_session(path, profile=None) -> Session:
    sp = str(path)
    # stream /plant/state into compact rows (t, inputs, channels); keep the rest as dicts
    state_rows: list = []

    def sink(topic, t, payload):
        if topic == TOPIC:
            state_rows.append((t, {"inputs": payload.get("inputs", {}),
                                   "channels": payload.get("channels", {})}))
        else:
            log.messages.setdefault(topic, []).append((t, payload))

    log = McapLog(path=sp)
    got = read_mcap(path, topics=[TOPIC, FLAT_TOPIC, "/events"], on_message=sink)
    got.messages.update(log.messages)
    log = got
    msgs = sorted(state_rows, key=lambda m: m[0])
    if not msgs and log.messages.get(FLAT_TOPIC):
        msgs = _from_flat(sorted(log.messages[FLAT_TOPIC], key=lambda m: m[0]), log, profile)
    if not msgs:
        raise HilError(f"{sp}: {TOPIC}: no plant samples in this log (topics: "
                       f"{', '.join(log.topics()) or 'none'})")
    meta = log.metadata.get("hil", {})
    prof_name = meta.get("profile") or (profile.name if profile is not None else None)
    if profile is not None:
        inputs = tuple(profile.model.inputs)
        chans = tuple(profile.model.channels)
    else:
        inputs = tuple(filter(None, meta.get("inputs", "").split(","))) or tuple(msgs[0][1].get("inputs", {}))
        chans = tuple(filter(None, meta.get("channels", "").split(","))) or tuple(msgs[0][1].get("channels", {}))
    t_ns = np.array([m[0] for m in msgs], dtype=np.int64)
    keep = np.concatenate(([True], np.diff(t_ns) > 0))   # strictly increasing
    rows = [m[1] for m, k in zip(msgs, keep) if k]
    t = (t_ns[keep] - t_ns[0]) * 1e-9

    def col(group, name):
        return np.array([_num(r.get(group, {}).get(name)) for r in rows], dtype=float)

    commands = {}
    for name in inputs:
        if not any(name in r.get("inputs", {}) for r in rows[:10]):
            raise HilError(f"{sp}: {TOPIC}.inputs: missing command '{name}'")
        commands[name] = col("inputs", name)
    measurements = {n: col("channels", n) for n in chans
                    if any(n in r.get("channels", {}) for r in rows[:10])}
    try:
        units = json.loads(meta.get("channel_units", "{}"))
    except ValueError:
        units = {}
    if profile is not None:
        units = {**signal_units(profile), **units}
    try:
        conditions = json.loads(log.metadata.get("session", {}).get("conditions", "{}"))
    except ValueError:
        conditions = {}
    faults = []
    for t_ev, ev in log.messages.get("/events", ()):
        if ev.get("kind") in ("fault_inserted", "fault") and ev.get("channel"):
            faults.append({"channel": ev["channel"], "code": str(ev.get("fault", ev.get("code", "inserted"))),
                           "t_start": (t_ev - t_ns[0]) * 1e-9,
                           "t_end": _num(ev.get("t_end_rel"), math.inf), "inserted": True})
    sess = Session(name=Path(sp).stem, t=t, commands=commands, measurements=measurements,
                   profile=prof_name, conditions=conditions,
                   description=f"logged run {meta.get('wall_start', '')}".strip(),
                   faults=[], source=sp, units={k: units.get(k, "") for k in list(commands) + list(measurements)},
                   meta={"t0_ns": int(t_ns[0]), "events_faults": faults})
    if log.recovery:
        sess.meta["recovery"] = log.recovery.get("note", "")
    return sess


def _from_flat(recs, log, profile):
    """The bridge's flat ``plant`` records (time after the step, the inputs applied during it,
    the outputs after it) in the session convention: a row at t_k holds the commands from
    t_k on and the outputs at t_k. The first row is the start (outputs unknown: NaN)."""
    meta = log.metadata.get("hil", {})
    if profile is not None:
        inputs, chans = tuple(profile.model.inputs), tuple(profile.model.channels)
    else:
        inputs = tuple(filter(None, meta.get("inputs", "").split(",")))
        chans = tuple(filter(None, meta.get("channels", "").split(",")))
    if len(recs) < 2:
        return []
    period = recs[1][0] - recs[0][0]
    rows = [(recs[0][0] - period, {"inputs": {n: recs[0][1].get(n) for n in inputs},
                                   "channels": {n: None for n in chans}})]
    for j, (t, r) in enumerate(recs):
        nxt = recs[j + 1][1] if j + 1 < len(recs) else r
        rows.append((t, {"inputs": {n: nxt.get(n) for n in inputs},
                         "channels": {n: r.get(n) for n in chans}}))
    return rows


def _num(v, default=math.nan) -> float:
    if v is None:
        return default
    try:
        return float(v)
    except (TypeError, ValueError):
        return default

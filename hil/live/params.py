"""The live view's parameters: what a Foxglove client (or the page) can read and set.

Names and values (Foxglove parameters are name -> value):

=============================  ==========================================================
``fault.<CH>.<KIND>``          a transducer fault on channel CH (drivers.FAULT_KINDS).
                               open_wire, short, stuck (hold): boolean, on/off. offset,
                               gain, noise, delay: a string, ``off`` or a number with an
                               optional unit as for ``hil run --fault`` (``5bar``, ``20ms``);
                               the bench shows the active value in SI with its unit.
``param.<NAME>``               a plant parameter the profile declares tunable
                               (``bridge.tunable``, e.g. ``param.load.payload``): a number
                               in its SI unit.
``ecu.<NAME>``                 a target of the reference controller on the bench's ECU
                               link (hil.runtime.ecu_link, e.g. ``ecu.target_height``): a
                               number in its SI unit; listed once the controller has
                               connected.
``net.<FRAME>.<KIND>``         a network fault on one of the bench's frames
                               (hil.runtime.netfaults), the kinds without a value: drop,
                               stale, id_type, fd (a frame of up to 8 bytes), and on an
                               E2E frame crc, counter_freeze: boolean, on until switched
                               off (``net_fault`` / ``net_clear``).
=============================  ==========================================================

:func:`describe` lists them for a bench (in the order of its channels), with their
current values; :func:`values_from_state` reads the values from a ``/bench/state`` record
(hil.live.feed.bench_state), so what a client sees is what the bench applies;
:func:`to_request` turns a client's change into the request for the bench's control path.
"""

from __future__ import annotations

from drivers.faults import FAULT_KINDS, KINDS_WITH_VALUE

BOOL_KINDS = tuple(k for k in FAULT_KINDS if k not in KINDS_WITH_VALUE)   # open_wire, short, stuck
NET_KINDS = ("drop", "crc", "counter_freeze", "stale", "id_type", "fd")  # the live view's buttons


def net_kinds(f) -> tuple[str, ...]:
    """The network fault buttons of sensor frame ``f`` (the kinds it can take)."""
    return tuple(k for k in NET_KINDS
                 if (k not in ("crc", "counter_freeze") or f.e2e)
                 and (k != "fd" or f.dlc <= 8)
                 and (k != "id_type" or not f.extended or f.frame_id <= 0x7FF))


def _unit(ch, kind: str) -> str:
    return {"gain": "-", "delay": "s"}.get(kind, ch.unit)


def fault_value(ch, kind: str):
    """The parameter value of fault ``kind`` on channel ``ch`` now."""
    if kind in BOOL_KINDS:
        return kind in ch.faults
    if kind not in ch.faults:
        return "off"
    return f"{ch.faults[kind]:g} {_unit(ch, kind)}"


def ecu_state(link) -> dict | None:
    """The reference controller as the bench's ECU link (hil.runtime.ecu_link.BenchLink)
    knows it (None without a link): its targets (SI) and their units, the input faults it
    reported."""
    if link is None:
        return None
    return {"connected": link.connected,
            "targets": {n: t.get("value") for n, t in link.targets.items()},
            "units": {n: t.get("unit") for n, t in link.targets.items()},
            "faults": list(link.faults)}


def ecu_parameters(ecu: dict | None) -> dict:
    """The ``ecu.<NAME>`` parameter specs of an ecu_state."""
    if not ecu:
        return {}
    units = ecu.get("units") or {}
    return {f"ecu.{n}": {"value": v, "type": "number", "ecu": n, "unit": units.get(n, "")}
            for n, v in (ecu.get("targets") or {}).items()}


def describe(channels: dict, port=None, link=None) -> dict:
    """``{"parameters": {name: {"value", "type", "channel", "kind", "unit"}}, "faults":
    {CH: [kinds]}, "from_state": True}`` for the bench's transducer channels, and with
    the bridge's ``port`` (hil.runtime.bridge.BridgePort) its tunable plant parameters
    (``{"value", "type": "number", "param", "unit", "description"}``) and the targets of
    the ECU ``link`` (None: none)."""
    params = {}
    if port is not None:
        for n, v in port.tunable_values().items():
            decl = port.params.get(n)
            params[f"param.{n}"] = {"value": v, "type": "number", "param": n,
                                    "unit": decl.unit, "description": getattr(decl, "description", "")}
        params.update(ecu_parameters(ecu_state(link)))
        active = {(a["frame"], a["fault"]) for a in port.snapshot().net_faults}
        for f in port.sensor_frames:
            for kind in net_kinds(f):
                params[f"net.{f.name}.{kind}"] = {
                    "value": (f.name, kind) in active, "type": "bool", "net": f.name,
                    "kind": kind, "channel": f"{f.name} (network)", "unit": ""}
    for name, ch in channels.items():
        for kind in FAULT_KINDS:
            params[f"fault.{name}.{kind}"] = {
                "value": fault_value(ch, kind), "type": "bool" if kind in BOOL_KINDS else "string",
                "channel": name, "kind": kind, "unit": _unit(ch, kind)}
    return {"parameters": params, "faults": {n: list(FAULT_KINDS) for n in channels},
            "from_state": True}


def values_from_state(desc: dict, state: dict) -> dict:
    """The parameter values a ``/bench/state`` record shows."""
    faults = state.get("faults") or {}
    tuned = state.get("parameters") or {}
    out = {n: p["value"] for n, p in ecu_parameters(state.get("ecu")).items()}
    for name, p in desc.get("parameters", {}).items():
        if "param" in p and p["param"] in tuned:
            out[name] = tuned[p["param"]]
        if "net" in p:                  # a network fault button: on while active
            out[name] = [p["net"], p["kind"]] in (state.get("net_faults") or [])
            continue
        if "kind" not in p:
            continue
        active = faults.get(p["channel"], {})
        kind = p["kind"]
        if p["type"] == "bool":
            out[name] = kind in active
        else:
            v = active.get(kind, "off") if kind in active else "off"
            out[name] = "off" if v == "off" else f"{v:g} {p['unit']}"
    return out


def to_request(desc: dict, name: str, value) -> dict:
    """A client's ``name = value`` as a request of the bench's control path
    (hil.runtime.control): ``fault`` (channel, kind, value: a text with a unit or None),
    ``clear`` (channel, kind) or ``set`` (name, value SI); ValueError for an unknown name
    or a bad value."""
    p = desc.get("parameters", {}).get(name)
    if p is None and str(name).startswith("ecu."):
        p = {"ecu": name[4:], "unit": "SI"}         # listed once the controller connected
    if p is None:
        raise ValueError(f"unknown parameter {name!r}")
    if "ecu" in p:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name}: expected a number in {p['unit']}, got {value!r}")
        return {"op": "set", "name": name, "value": float(value)}
    if "param" in p:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name}: expected a number in {p['unit']}, got {value!r}")
        return {"op": "set", "name": p["param"], "value": float(value)}
    if "net" in p:
        if not isinstance(value, bool):
            raise ValueError(f"{name}: expected true or false, got {value!r}")
        return ({"op": "net_fault", "frame": p["net"], "kind": p["kind"]} if value
                else {"op": "net_clear", "frame": p["net"], "kind": p["kind"]})
    ch, kind = p["channel"], p["kind"]
    if p["type"] == "bool":
        if not isinstance(value, bool):
            raise ValueError(f"{name}: expected true or false, got {value!r}")
        return ({"op": "fault", "channel": ch, "kind": kind, "value": None} if value
                else {"op": "clear", "channel": ch, "kind": kind})
    text = str(value).strip().replace(" ", "")
    if text.lower() in ("off", "", "none"):
        return {"op": "clear", "channel": ch, "kind": kind}
    return {"op": "fault", "channel": ch, "kind": kind, "value": text}

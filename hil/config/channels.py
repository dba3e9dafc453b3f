"""The profile's transducer channels: ``profiles/sensors.yaml`` + the profile's ``channels:``.

:func:`build_channels` (from a loaded :class:`~hil.profiles.Profile`) and
:func:`build_channels_from_raw` (from the raw YAML dict, usable before the plant parameters
of a profile are complete) return ``{channel_name: drivers.AnalogChannel}`` in the profile's
order. Sensor and ADC types come from ``profiles/sensors.yaml``; a profile's own ``sensors:``
and ``adcs:`` sections add to or replace them. A broken entry is one
:class:`~hil.profiles.ProfileError` line ``FILE: KEY: PROBLEM``, FILE being the file the key
is in.

Fault strings (``hil run --fault``, later the bridge): ``CH:KIND[=VALUE]``, see
:func:`parse_fault`.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Iterable


import hil.config.units as units
from drivers import AnalogChannel, ChannelConfigError, FAULT_KINDS, build_channel
from hil.errors import HilError
from hil.config.schema import ProfileError
from hil.config.yamlfile import read_yaml
from profiles import PROFILE_DIR

SENSORS_FILE = PROFILE_DIR / "sensors.yaml"


def load_types(path: str | Path = SENSORS_FILE) -> tuple[dict, dict]:
    """The ``sensors:`` and ``adcs:`` tables of a types file (raw dicts)."""
    path = Path(path)
    raw = read_yaml(path, ProfileError)
    if not isinstance(raw, dict):
        raise ProfileError(f"{path}: -: expected a mapping with sensors and adcs")
    out = []
    for sec in ("sensors", "adcs"):
        tab = raw.get(sec) or {}
        if not isinstance(tab, dict):
            raise ProfileError(f"{path}: {sec}: expected a mapping of type name -> entry")
        out.append(tab)
    return out[0], out[1]


def build_channels_from_raw(raw: dict, path: str | Path,
                            sensors_path: str | Path = SENSORS_FILE) -> dict[str, AnalogChannel]:
    """Channels of a raw profile dict; ``path`` names the profile file in errors."""
    spath, tpath = str(path), str(sensors_path)
    sensors, adcs = load_types(sensors_path)
    origin = {f"sensors.{k}": tpath for k in sensors} | {f"adcs.{k}": tpath for k in adcs}
    for sec, tab in (("sensors", sensors), ("adcs", adcs)):
        local = raw.get(sec)
        if local is None:
            continue
        if not isinstance(local, dict):
            raise ProfileError(f"{spath}: {sec}: expected a mapping of type name -> entry")
        tab = dict(tab)
        tab.update(local)
        origin.update({f"{sec}.{k}": spath for k in local})
        if sec == "sensors":
            sensors = tab
        else:
            adcs = tab
    entries = raw.get("channels")
    if entries is None:
        return {}
    if not isinstance(entries, dict):
        raise ProfileError(f"{spath}: channels: expected a mapping of channel name -> entry")
    channels: dict[str, AnalogChannel] = {}
    for name, entry in entries.items():
        try:
            channels[str(name)] = build_channel(str(name), entry, sensors, adcs, units)
        except ChannelConfigError as e:
            head = ".".join(e.key.split(".")[:2])
            raise ProfileError(f"{origin.get(head, spath)}: {e.key}: {e.problem}") from None
    return channels


def build_channels(profile) -> dict[str, AnalogChannel]:
    """Channels of a loaded profile (``profile.raw``, ``profile.path``)."""
    return build_channels_from_raw(profile.raw, profile.path)


# ---------------------------------------------------------------- fault strings
_NUM = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(\S*)\s*$")


def parse_fault(text: str, channels: dict[str, AnalogChannel],
                where: str = "--fault") -> tuple[str, str, float | None, bool]:
    """``CH:KIND[=VALUE]`` -> (channel, kind, SI value or None, remove).

    VALUE is a number with an optional unit (``p_cyl:offset=5bar``, ``x_fork:delay=20ms``).
    A bare number is in the channel's display unit for stuck, offset and noise (bar for a
    pressure channel shown in bar), a factor for gain, seconds for delay. ``=off`` removes
    the fault instead (``p_cyl:offset=off``).
    """
    def bad(problem: str) -> HilError:
        return HilError(f"{where}: {text}: {problem}")

    head, sep, val = str(text).partition("=")
    ch_name, colon, kind = head.partition(":")
    ch_name, kind, val = ch_name.strip(), kind.strip(), val.strip()
    if not colon or not ch_name or not kind:
        raise bad("expected CH:KIND[=VALUE], e.g. p_cyl:offset=5bar")
    if ch_name not in channels:
        raise bad(f"unknown channel '{ch_name}' (channels: {', '.join(channels) or 'none'})")
    if kind not in FAULT_KINDS:
        raise bad(f"unknown fault kind '{kind}' (kinds: {', '.join(FAULT_KINDS)})")
    ch = channels[ch_name]
    if sep and val.lower() == "off":
        return ch_name, kind, None, True
    if not sep or val == "":
        return ch_name, kind, None, False
    m = _NUM.match(val)
    if not m:
        raise bad(f"value '{val}' is not a number with an optional unit")
    number, unit = float(m.group(1)), m.group(2)
    expected = {"gain": "-", "delay": "s"}.get(kind, ch.unit)
    default_unit = {"gain": "-", "delay": "s"}.get(kind, ch.display_unit)
    try:
        si = float(units.convert(number, unit or default_unit, expected))
    except units.UnitError as e:
        raise bad(str(e)) from None
    return ch_name, kind, si, False


def apply_faults(channels: dict[str, AnalogChannel], texts: Iterable[str],
                 where: str = "--fault") -> list[dict]:
    """Insert (or with ``=off`` remove) each fault string; the events, in order."""
    events = []
    for text in texts or ():
        name, kind, value, remove = parse_fault(text, channels, where)
        try:
            ch = channels[name]
            events.append(ch.clear_fault(kind) if remove else ch.insert_fault(kind, value))
        except ValueError as e:
            raise HilError(f"{where}: {text}: {e}") from None
    return events


def all_events(channels: dict[str, AnalogChannel]) -> list[dict]:
    """Every channel's fault events so far (profile faults first, per channel)."""
    return [ev for ch in channels.values() for ev in ch.events]


def describe(channels: dict[str, AnalogChannel]) -> list[dict[str, Any]]:
    """One row per channel, for notes and logs."""
    return [ch.describe() for ch in channels.values()]

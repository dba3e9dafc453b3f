"""The units a person reads a bench's signals in: a test's failure text, its plots and its
report show each signal in its display unit, not in the bench's SI.

A signal's display unit is, in this order:

- a plant output that is a transducer channel (``p_cyl``, ``x_fork``): the channel's
  ``display_unit`` in the profile (bar, mm, rpm);
- ``sensor.CH`` (and ``sensor.CH.FORM``): what the channel sends, ``counts``, ``V`` or, as a
  measured value, the channel's display unit;
- ``u.IN`` and ``cmd.IN``: the unit the ECU's own DBC gives the command signal (rpm on
  forklift_ecu's LIFT_CTRL_REQ); with the bench's own contract, whose command signals are SI
  (rad/s), the display unit the profile's channels give that quantity when they agree on
  one (rpm for rad/s on the forklift), else the contract's unit;
- ``ecu.FRAME.SIGNAL``: the ECU's DBC unit, in which the bench already records it;
- anything else: as the bench records it (SI), its unit where it is known.

:class:`Display` converts values with hil.config.units; a name it does not know passes
unchanged, without a unit.
"""

from __future__ import annotations

import math

from hil.config.units import UNITS
from hil.contract.dbc import contract_for, profile_channels
from hil.contract.model import SignalKind

FORMS = ("counts", "volts", "value")


def _same_dim(a: str, b: str) -> bool:
    return a in UNITS and b in UNITS and UNITS[a][0] == UNITS[b][0]


class Display:
    """Each signal name of a bench of ``profile`` -> (recorded unit, display unit)."""

    def __init__(self, profile, contract=None, channels=None):
        channels = channels if channels is not None else profile_channels(profile)
        contract = contract if contract is not None else contract_for(profile, channels=channels,
                                                                      warn=None)
        self.units: dict[str, tuple[str, str]] = {}
        by_dim: dict[str, set[str]] = {}
        for name, ch in channels.items():
            si, disp = str(ch.unit), str(getattr(ch, "display_unit", ch.unit) or ch.unit)
            self.units[name] = (si, disp)
            if si in UNITS:
                by_dim.setdefault(UNITS[si][0], set()).add(disp)
        for name in profile.model.outputs:
            if name.startswith("E_"):
                self.units.setdefault(name, ("J", "kJ"))     # the energy ledger [J]
        # sensor.CH: the first form the frames carry (the bridge's order: the frame with the
        # tick last); sensor.CH.FORM each form
        first: dict[str, str] = {}
        for f in sorted(contract.sensors, key=lambda f: bool(f.by_kind(SignalKind.TICK))):
            for s in f.by_kind(SignalKind.CHANNEL):
                first.setdefault(s.ref, s.channel_form)
        for name, form in first.items():
            for n, fm in ((f"sensor.{name}", form),
                          *((f"sensor.{name}.{x}", x) for x in FORMS)):
                if fm == "counts":
                    self.units[n] = ("counts", "counts")
                elif fm == "volts":
                    self.units[n] = ("V", "V")
                elif name in self.units:
                    self.units[n] = self.units[name]
        for f in contract.commands:
            src = {s.name: s for s in (f.source_message.signals if f.source_message else ())}
            for s in f.by_kind(SignalKind.INPUT):
                si = s.unit
                dbc = getattr(src.get(s.name), "unit", None) or ""
                if dbc and dbc != si and _same_dim(dbc, si):
                    disp = dbc
                else:
                    agree = by_dim.get(UNITS[si][0], set()) if si in UNITS else set()
                    disp = next(iter(agree)) if len(agree) == 1 else si
                for n in (f"u.{s.ref}", f"cmd.{s.ref}"):
                    self.units.setdefault(n, (si, disp))
        # the ECU's frames (hil.contract.model.EcuFrame: mapped or not, as its DBC has them)
        ecu = [(e.name, e.message) for e in (getattr(contract, "ecu_frames", None) or ())]
        for name, msg in ecu + [(f.name, f.source_message or f.message) for f in contract.frames]:
            for sg in (msg.signals if msg is not None else ()):
                if sg.unit:
                    self.units.setdefault(f"ecu.{name}.{sg.name}", (sg.unit, sg.unit))
        self.units.setdefault("t", ("s", "s"))

    def unit(self, name: str) -> str:
        """The display unit of ``name`` ('' for none, '-' shown as nothing)."""
        u = self.units.get(name, ("", ""))[1]
        return "" if u in ("-", "") else u

    def _conv(self, name: str):
        si, disp = self.units.get(name, ("", ""))
        if si == disp or not _same_dim(si, disp):
            return None
        _d, f_si, o_si = UNITS[si]
        _d, f_d, o_d = UNITS[disp]
        return f_si, o_si, f_d, o_d

    def value(self, name: str, v):
        """``v`` (a number or a numpy array as the bench records it) in the display unit."""
        c = self._conv(name)
        if c is None or v is None:
            return v
        f_si, o_si, f_d, o_d = c
        return (v * f_si + o_si - o_d) / f_d

    def delta(self, name: str, d):
        """A difference (a tolerance, a band's width) in the display unit."""
        c = self._conv(name)
        if c is None or d is None:
            return d
        return d * c[0] / c[2]

    def fmt(self, name: str, v, delta: bool = False) -> str:
        """``v`` in the display unit with its unit, ``1502.3 mm``."""
        if v is None:
            return "-"
        x = self.delta(name, v) if delta else self.value(name, v)
        u = self.unit(name)
        try:
            x = float(x)
        except (TypeError, ValueError):
            return str(x)
        s = f"{x:.6g}" if math.isfinite(x) else str(x)
        return f"{s} {u}" if u else s

    def label(self, name: str) -> str:
        """An axis label: ``x_fork [mm]``."""
        u = self.unit(name)
        return f"{name} [{u}]" if u else name


class NoDisplay(Display):
    """Every name as recorded (no profile at hand)."""

    def __init__(self):
        self.units = {}

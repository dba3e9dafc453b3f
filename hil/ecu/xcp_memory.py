"""The reference controller's memory as an XCP master sees it: a table of variables (name,
address, type, unit, measurement or characteristic) over one bytearray, and the A2L file
(ASAM MCD-2 MC) written from the same table, so the two cannot drift apart.

The controller's state lives in its cycle's attributes (hil.ecu.cycles); the memory is
their image: :meth:`XcpMemory.refresh` copies each measurement into its bytes (the XCP slave
calls it at each control tick while a DAQ list runs, and before an UPLOAD), and a DOWNLOAD
into a characteristic's bytes is checked (finite, within the table's limits) and written
back into the cycle at once, so the next tick computes with it.

Addresses: measurements from 0x00010000, characteristics from 0x00020000, 4-byte aligned,
in the table's order; the identification strings of GET_ID at 0x000F0000 (read-only).
Byte order little endian (Intel), address granularity one byte, address extension 0.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Callable

from hil.errors import HilError

MEAS_BASE = 0x0001_0000
CHAR_BASE = 0x0002_0000
ID_BASE = 0x000F_0000

# A2L data type -> struct format (little endian)
TYPES = {"UBYTE": "<B", "SBYTE": "<b", "UWORD": "<H", "SWORD": "<h", "ULONG": "<I",
         "SLONG": "<i", "FLOAT32_IEEE": "<f", "FLOAT64_IEEE": "<d"}
# A2L data type -> pyxcp's DAQ type name
DAQ_TYPES = {"UBYTE": "U8", "SBYTE": "I8", "UWORD": "U16", "SWORD": "I16", "ULONG": "U32",
             "SLONG": "I32", "FLOAT32_IEEE": "F32", "FLOAT64_IEEE": "F64"}

# the forklift cycle's phases, by number (the A2L's verbal table of State)
FORKLIFT_PHASES = ("idle", "lift", "stop_top", "hold", "lower", "stop_bottom", "done", "fault")


@dataclass
class Variable:
    """One entry of the table. ``get`` reads the controller's value (a measurement, and a
    characteristic's current value); ``put`` writes a characteristic back into it."""
    name: str
    kind: str                      # "measurement" | "characteristic"
    dtype: str                     # an A2L data type (TYPES)
    unit: str
    doc: str
    get: Callable[[], float]
    put: Callable[[float], None] | None = None
    lo: float = -1e30
    hi: float = 1e30
    verbal: tuple[str, ...] | None = None    # a state's names by number (COMPU_VTAB)
    address: int = 0

    @property
    def size(self) -> int:
        return struct.calcsize(TYPES[self.dtype])


def _phase_no(phases: tuple[str, ...], cycle) -> Callable[[], float]:
    index = {p: i for i, p in enumerate(phases)}
    return lambda: index.get(str(getattr(cycle, "phase", "")), 255)


def variables_for(ctl) -> list[Variable]:
    """The table of the controller ``ctl`` (hil.ecu.controller.Controller) for its cycle.

    Forklift (lift_hold_lower): State, Position, PosError (the move's target minus the
    decoded position), PidInt (the approach loop's integral of the distance to go), SpeedRef
    (the pump speed command), SpeedGain (its estimate of fork speed per pump speed), the
    targets; characteristics Kp and Ki, the approach loop's
    gains (hil.ecu.cycles.ForkliftCycle). Wheel loader: State, Position, PosError, the
    targets; characteristics the opening's valve and pump settings.
    """
    cyc = getattr(ctl.cycle, "inner", ctl.cycle)       # a playback's own cycle
    meas = ctl.meas
    pos = getattr(cyc, "position", None)
    tick = Variable("Tick", "measurement", "ULONG", "-", "the bench cycle of the last control tick",
                    lambda: (ctl.k or 0) & 0xFFFFFFFF)
    x = Variable("Position", "measurement", "FLOAT32_IEEE", "m",
                 f"the decoded position ({pos})", lambda: meas.get(pos, math.nan))
    if hasattr(cyc, "kp"):                  # the forklift's lift_hold_lower
        return [
            Variable("State", "measurement", "UBYTE", "-", "the cycle's phase",
                     _phase_no(FORKLIFT_PHASES, ctl.cycle), verbal=FORKLIFT_PHASES),
            tick, x,
            Variable("PosError", "measurement", "FLOAT32_IEEE", "m",
                     "the move's target minus the decoded position", lambda: cyc.pos_error(
                         meas.get(pos, math.nan))),
            Variable("PidInt", "measurement", "FLOAT32_IEEE", "m*s",
                     "the approach loop's integral of the distance to go", lambda: cyc.integ),
            Variable("SpeedRef", "measurement", "FLOAT32_IEEE", "rad/s",
                     "the pump speed command", lambda: cyc.w),
            Variable("SpeedGain", "measurement", "FLOAT32_IEEE", "m/rad",
                     "the cycle's estimate of fork speed per pump speed (0: none yet)",
                     lambda: cyc.gain or 0.0),
            Variable("TargetHeight", "measurement", "FLOAT32_IEEE", "m", "the lift's target",
                     lambda: cyc.target),
            Variable("BottomHeight", "measurement", "FLOAT32_IEEE", "m", "the lower's target",
                     lambda: cyc.bottom),
            Variable("Kp", "characteristic", "FLOAT32_IEEE", "1/s",
                     "approach loop: fork speed per metre to go",
                     lambda: cyc.kp, lambda v: setattr(cyc, "kp", v), lo=0.1, hi=1000.0),
            Variable("Ki", "characteristic", "FLOAT32_IEEE", "1/s^2",
                     "approach loop: fork speed per metre-second of the integral",
                     lambda: cyc.ki, lambda v: setattr(cyc, "ki", v), lo=0.0, hi=1000.0),
        ]
    plan = ("idle",) + tuple(getattr(cyc, "plan", ()))
    return [
        Variable("State", "measurement", "UBYTE", "-", "the cycle's phase",
                 _phase_no(plan, ctl.cycle), verbal=plan),
        tick, x,
        Variable("PosError", "measurement", "FLOAT32_IEEE", "m",
                 "the top minus the decoded position", lambda: cyc.top - meas.get(pos, math.nan)),
        Variable("TargetTop", "measurement", "FLOAT32_IEEE", "m", "the lift's target",
                 lambda: cyc.top),
        Variable("BottomHeight", "measurement", "FLOAT32_IEEE", "m", "the lower's target",
                 lambda: cyc.bottom),
        Variable("ValveOpening", "characteristic", "FLOAT32_IEEE", "-",
                 "the directional valve's opening of the cycle", lambda: cyc.u_valve,
                 lambda v: setattr(cyc, "u_valve", v), lo=0.0, hi=1.0),
        Variable("PumpSetting", "characteristic", "FLOAT32_IEEE", "-",
                 "the pump's setting of the cycle", lambda: cyc.u_pump,
                 lambda v: setattr(cyc, "u_pump", v), lo=0.0, hi=1.0),
    ]


def place(table: list[Variable]) -> list[Variable]:
    """Give each variable its address: measurements from MEAS_BASE, characteristics from
    CHAR_BASE, each 4-byte aligned, in the table's order."""
    nxt = {"measurement": MEAS_BASE, "characteristic": CHAR_BASE}
    names = set()
    for v in table:
        if v.name in names:
            raise HilError(f"xcp: variable {v.name}: twice in the table")
        names.add(v.name)
        v.address = nxt[v.kind]
        nxt[v.kind] += (v.size + 3) & ~3
    return table


class XcpMemory:
    """The bytes behind the table: one bytearray per area (measurements, characteristics,
    identification), read and written by address."""

    def __init__(self, table: list[Variable], ids: dict[int, bytes]):
        self.table = place(table)
        self.by_name = {v.name: v for v in table}
        self.areas = []                 # (base, bytearray, writable)
        for kind, base in (("measurement", MEAS_BASE), ("characteristic", CHAR_BASE)):
            vs = [v for v in table if v.kind == kind]
            end = max((v.address + v.size for v in vs), default=base)
            self.areas.append((base, bytearray(end - base), kind == "characteristic"))
        self.ids = {}                   # GET_ID type -> (address, length)
        blob = bytearray()
        for t, text in sorted(ids.items()):
            self.ids[t] = (ID_BASE + len(blob), len(text))
            blob += text
        self.areas.append((ID_BASE, blob, False))
        self._meas = [(v.address - MEAS_BASE, struct.Struct(TYPES[v.dtype]), v.get,
                       v.dtype.startswith("FLOAT")) for v in table if v.kind == "measurement"]
        self._chars = [v for v in table if v.kind == "characteristic"]
        self.refresh_chars()

    def refresh(self) -> None:
        """Copy every measurement's value into its bytes (a NaN stays NaN in a float; an
        integer type gets 0 for a value it cannot hold)."""
        buf = self.areas[0][1]
        for off, st, get, flt in self._meas:
            v = get()
            if not flt:
                v = int(v) if v == v else 0
            try:
                st.pack_into(buf, off, v)
            except struct.error:
                st.pack_into(buf, off, 0)

    def refresh_chars(self) -> None:
        """Copy every characteristic's value (the cycle's) into its bytes."""
        buf = self.areas[1][1]
        for v in self._chars:
            struct.pack_into(TYPES[v.dtype], buf, v.address - CHAR_BASE, v.get())

    def _area(self, addr: int, n: int):
        for base, buf, writable in self.areas:
            if base <= addr and addr + n <= base + len(buf):
                return base, buf, writable
        return None

    def readable(self, addr: int, n: int) -> bool:
        return n >= 0 and self._area(addr, n) is not None

    def read(self, addr: int, n: int) -> bytes | None:
        a = self._area(addr, n)
        if a is None:
            return None
        base, buf, _ = a
        return bytes(buf[addr - base: addr - base + n])

    def write(self, addr: int, data: bytes) -> str | None:
        """Write ``data`` at ``addr`` into the characteristics; None when done, else why not
        (``access``: no memory there; ``protected``: a measurement or the identification;
        ``range``: a value not finite or outside its limits, nothing written)."""
        a = self._area(addr, len(data))
        if a is None:
            return "access"
        base, buf, writable = a
        if not writable:
            return "protected"
        old = bytes(buf)
        buf[addr - base: addr - base + len(data)] = data
        touched = [v for v in self._chars
                   if v.address < addr + len(data) and addr < v.address + v.size]
        for v in touched:
            (val,) = struct.unpack_from(TYPES[v.dtype], buf, v.address - base)
            if not (math.isfinite(val) and v.lo <= val <= v.hi):
                buf[:] = old
                return "range"
        for v in touched:
            (val,) = struct.unpack_from(TYPES[v.dtype], buf, v.address - base)
            v.put(float(val))
        return None


# ---------------------------------------------------------------------------- the A2L
def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(float(x))


def _ident(s: str) -> str:
    return "".join(c if c.isalnum() or c == "_" else "_" for c in s)


def a2l_text(table: list[Variable], *, project: str, can: dict, daq: dict,
             ecu_id: str) -> str:
    """The A2L (ASAM MCD-2 MC 1.7) of the table: a MEASUREMENT per measurement, a
    CHARACTERISTIC (VALUE) per characteristic, each with its address, type, unit and
    limits; a verbal conversion for a state; the XCP on CAN ids in MOD_PAR's comment and
    the DAQ event in MOD_COMMON's (no IF_DATA: it needs the vendor's AML)."""
    place(table)
    name = _ident(project)
    out = ['ASAP2_VERSION 1 71', f'/begin PROJECT {name} "{project}: the HIL reference controller"',
           f'  /begin MODULE {name} "the reference controller\'s variables (hil.ecu.xcp_memory)"',
           '    /begin MOD_COMMON ""',
           '      BYTE_ORDER MSB_LAST',
           '      ALIGNMENT_BYTE 1', '      ALIGNMENT_WORD 1', '      ALIGNMENT_LONG 1',
           '      ALIGNMENT_FLOAT32_IEEE 1', '      ALIGNMENT_FLOAT64_IEEE 1',
           '    /end MOD_COMMON',
           f'    /begin MOD_PAR "XCP on CAN: master->slave 0x{can["cmd_id"]:X}, '
           f'slave->master 0x{can["res_id"]:X}; DAQ event 0 \'{daq["event"]}\' every '
           f'{daq["period_s"] * 1e3:g} ms; timestamp unit 1 us x {daq["ticks"]}"',
           f'      ECU "{ecu_id}"',
           '    /end MOD_PAR']
    for v in table:
        cm = f"CM_{v.name}"
        if v.verbal:
            out += [f'    /begin COMPU_METHOD {cm} "{v.doc}" TAB_VERB "%3.0" "{v.unit}"',
                    f'      COMPU_TAB_REF VT_{v.name}', '    /end COMPU_METHOD',
                    f'    /begin COMPU_VTAB VT_{v.name} "{v.doc}" TAB_VERB {len(v.verbal)}']
            out += [f'      {i} "{p}"' for i, p in enumerate(v.verbal)]
            out += ['    /end COMPU_VTAB']
        else:
            out += [f'    /begin COMPU_METHOD {cm} "{v.doc}" IDENTICAL "%12.6" "{v.unit}"',
                    '    /end COMPU_METHOD']
    for v in table:
        lo, hi = (v.lo, v.hi) if not v.verbal else (0, len(v.verbal) - 1)
        if v.dtype in ("UBYTE", "UWORD", "ULONG"):
            lo, hi = max(lo, 0), min(hi, 2 ** (8 * v.size) - 1)
        if v.kind == "measurement":
            out += [f'    /begin MEASUREMENT {v.name} "{v.doc}"',
                    f'      {v.dtype} CM_{v.name} 0 0 {_num(lo)} {_num(hi)}',
                    f'      ECU_ADDRESS 0x{v.address:08X}',
                    f'      PHYS_UNIT "{v.unit}"',
                    '    /end MEASUREMENT']
        else:
            out += [f'    /begin RECORD_LAYOUT RL_{v.name}', f'      FNC_VALUES 1 {v.dtype} '
                    'COLUMN_DIR DIRECT', '    /end RECORD_LAYOUT',
                    f'    /begin CHARACTERISTIC {v.name} "{v.doc}"',
                    f'      VALUE 0x{v.address:08X} RL_{v.name} 0 CM_{v.name} {_num(lo)} {_num(hi)}',
                    f'      PHYS_UNIT "{v.unit}"',
                    '    /end CHARACTERISTIC']
    out += ['  /end MODULE', '/end PROJECT', '']
    return "\n".join(out)

"""An external contract: the ECU team's DBC (or ARXML, KCD: cantools loads all three) and the
profile's ``contract:`` mapping that binds its signals to the rig (hil.config.schema has the
mapping's format and checks its shape when the profile loads).

:func:`external_contract` checks the mapping against the DBC and the rig and builds the same
:class:`~hil.contract.model.Contract` that hil.contract.dbc builds from our own frame spec,
so the bridge and the reference controller (both through hil.contract.endpoint) run on it
unchanged. What it checks, one line each (``FILE: contract.frames.F.signals.S: problem``):
the frame and the signal exist in the DBC; a frame's direction agrees with the DBC's sender
when ``bench_node`` is given; the DBC gives the frame a cycle time (``GenMsgCycleTime``,
1 ms .. 1 s) that is a whole number of bench periods; a plant input sits in a command frame
and a channel, output, tick or state in a sensor frame; the unit is one of hil.config.units
and of the right dimension; the signal's range holds the channel's span (its counts, its
output volts or its engineering range); tick and state are unscaled integers; an E2E frame
names its CRC and counter signals and they sit where the scheme puts them.

The frames the bench uses are *SI views* of the DBC's messages: the same ids, lengths, bit
positions, byte orders and multiplexing, each mapped signal's conversion composed with its
unit's conversion to SI (``si = raw * scale * f + offset * f + o``, hil.config.units). The
bytes on the wire are the DBC's; the values the bench reads and writes are SI. A channel
signal ``as: counts`` carries the channel's ADC counts (scale 1), ``as: volts`` its output
voltage, ``as: value`` the value the DAQ measured, in engineering units.
"""

from __future__ import annotations

import copy

import cantools
from cantools.database.can import Database
from cantools.database.conversion import BaseConversion

from hil.config.schema import ContractSection
from hil.config.units import UNITS
from hil.contract import e2e, j1939
from hil.contract.model import (E2E_KINDS, SENSOR_KINDS, Contract, EcuFrame, FrameDef, SignalDef,
                                SignalKind, set_fail)
from hil.errors import HilError

CYCLE_MIN_MS, CYCLE_MAX_MS = 1, 1000
TOL = 1e-9


def load_database(section: ContractSection, source: str) -> Database:
    """The DBC/ARXML/KCD of the contract, loaded by cantools."""
    try:
        return cantools.database.load_file(str(section.file), database_format=section.format,
                                           strict=True)
    except Exception as e:          # cantools raises its own errors and ValueErrors
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise HilError(f"{section.file}: -: cantools cannot load it: {msg}") from None


def signal_bits(sig) -> set[int]:
    """The payload bits a cantools signal occupies, numbered byte * 8 + bit (bit 0 = LSB)."""
    if sig.byte_order == "little_endian":
        return set(range(sig.start, sig.start + sig.length))
    out, pos = set(), sig.start         # Motorola: start is the MSB, sawtooth numbering
    for _ in range(sig.length):
        out.add(pos)
        pos = pos + 15 if pos % 8 == 0 else pos - 1
    return out


def _raw_range(sig) -> tuple[float, float]:
    if sig.conversion.is_float:
        big = 3.4e38 if sig.length == 32 else 1.7e308
        return -big, big
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def _scaled_range(sig) -> tuple[float, float]:
    """The signal's range in its DBC unit: the DBC's min/max, else what its bits hold."""
    rlo, rhi = _raw_range(sig)
    a, b = rlo * sig.scale + sig.offset, rhi * sig.scale + sig.offset
    lo, hi = min(a, b), max(a, b)
    if sig.minimum is not None:
        lo = max(lo, float(sig.minimum))
    if sig.maximum is not None:
        hi = min(hi, float(sig.maximum))
    return lo, hi


def _unit_of(sig, override) -> str:
    u = override if override is not None else (sig.unit or "-")
    return u


class _Problems:
    def __init__(self, collect: list | None):
        self.collect = collect

    def __call__(self, text: str) -> None:
        if self.collect is None:
            raise HilError(text)
        self.collect.append(text)


def external_contract(name: str, section: ContractSection, *, inputs, outputs, channels,
                      bitrate: int, period_s: float, source: str,
                      problems: list | None = None) -> Contract:
    """Check the mapping against the DBC and the rig, and build the contract.

    ``problems``: None raises the first problem (HilError); a list collects every problem
    (one line each, ``hil contract check``) and the frames that are sound are still built."""
    bad = _Problems(problems)
    db = load_database(section, source)
    by_name = {m.name: m for m in db.messages}
    period_ms = period_s * 1e3
    frames: list[FrameDef] = []
    seen: dict[tuple, str] = {}
    for fname, fmap in section.frames.items():
        where = f"{source}: contract.frames.{fname}"
        msg = by_name.get(fname)
        if msg is None:
            have = ", ".join(sorted(by_name)) or "none"
            bad(f"{where}: no such frame in {section.file.name} (it has {have})")
            continue
        n0 = len(problems) if problems is not None else 0
        direction = fmap.direction
        ident = (msg.frame_id, bool(msg.is_extended_frame), bool(msg.is_fd))
        if ident in seen:
            bad(f"{where}: the same frame (id 0x{msg.frame_id:X}) as {seen[ident]}")
        seen[ident] = fname
        if section.bench_node and msg.senders:
            bench_sends = section.bench_node in msg.senders
            if direction == "command" and bench_sends:
                bad(f"{where}.direction: command (ECU -> bench), but {section.file.name} has "
                    f"{section.bench_node} sending it")
            if direction == "sensor" and not bench_sends:
                bad(f"{where}.direction: sensor (bench -> ECU), but {section.file.name} has "
                    f"{', '.join(msg.senders)} sending it, not {section.bench_node}")
        cyc = msg.cycle_time
        if cyc is None:
            bad(f"{where}: {section.file.name} gives it no cycle time (GenMsgCycleTime)")
            cyc = period_ms
        elif not CYCLE_MIN_MS <= cyc <= CYCLE_MAX_MS:
            bad(f"{where}: cycle time {cyc} ms is outside {CYCLE_MIN_MS}..{CYCLE_MAX_MS} ms")
        elif abs(cyc / period_ms - round(cyc / period_ms)) > 1e-9 or cyc < period_ms - TOL:
            bad(f"{where}: cycle time {cyc} ms is not a whole number of bench periods "
                f"({period_ms:g} ms)")
        if msg.is_container:
            bad(f"{where}: a container frame (AUTOSAR) is not supported")
            continue
        if not msg.is_fd and msg.length > 8:
            bad(f"{where}: {msg.length} bytes in a classic CAN frame")
        muxed = msg.is_multiplexed()
        if muxed and direction == "command":
            bad(f"{where}: a multiplexed frame is supported as a sensor frame only")
        sigs_by_name = {s.name: s for s in msg.signals}
        view = copy.deepcopy(msg)
        vsig = {s.name: s for s in view.signals}
        defs: list[SignalDef] = []
        roles: dict[str, object] = {}
        for sname, sm in fmap.signals.items():
            w = f"{where}.signals.{sname}"
            sig = sigs_by_name.get(sname)
            if sig is None:
                bad(f"{w}: no such signal in frame {fname} of {section.file.name} (it has "
                    f"{', '.join(sigs_by_name)})")
                continue
            kind = sm.kind
            if kind == SignalKind.INPUT and direction != "command":
                bad(f"{w}: a plant input belongs in a command frame (wrong direction)")
                continue
            if kind in SENSOR_KINDS and direction != "sensor":
                bad(f"{w}: a {kind} signal belongs in a sensor frame (wrong direction)")
                continue
            if kind == SignalKind.INPUT and sm.ref not in inputs:
                bad(f"{w}.input: {sm.ref!r} is not an input of the rig ({', '.join(inputs)})")
                continue
            if kind == SignalKind.OUTPUT and sm.ref not in outputs:
                bad(f"{w}.output: {sm.ref!r} is not an output of the rig")
                continue
            if kind in E2E_KINDS:
                if fmap.e2e == "none":
                    bad(f"{w}.role: {kind}, but the frame has e2e: none")
                    continue
                roles[kind] = sig
            unit = _unit_of(sig, sm.unit)
            if unit == "":
                unit = "-"
            f_si, o_si = 1.0, 0.0
            lo, hi = _scaled_range(sig)
            carries = None
            if (kind in (SignalKind.TICK, SignalKind.STATE, *E2E_KINDS)
                    or (kind == SignalKind.CHANNEL and sm.carries == "counts")):
                if sig.conversion.is_float or sig.scale != 1 or sig.offset != 0:
                    what = "counts" if kind == SignalKind.CHANNEL else kind
                    bad(f"{w}: {what} must be an unscaled integer (scale {sig.scale:g}, offset "
                        f"{sig.offset:g} in {section.file.name})")
                    continue
            if kind == SignalKind.TICK and (sig.is_signed or sig.length < 8):
                bad(f"{w}: a tick must be unsigned with at least 8 bits")
                continue
            if (kind in (SignalKind.INPUT, SignalKind.OUTPUT)
                    or (kind == SignalKind.CHANNEL and sm.carries != "counts")):
                if unit not in UNITS:
                    bad(f"{w}: unit '{unit}' of {section.file.name} is not one hil knows "
                        f"(hil.config.units); give the mapping a unit:")
                    continue
                dim, f_si, o_si = UNITS[unit]
            if kind == SignalKind.CHANNEL:
                ch = (channels or {}).get(sm.ref)
                if ch is None:
                    bad(f"{w}.channel: {sm.ref!r} is not a transducer channel of the profile")
                    continue
                carries = sm.carries
                if carries == "counts":
                    span, got = (0.0, float(ch.counts_max)), (lo, hi)
                    shown = f"0..{ch.counts_max} counts"
                elif carries == "volts":
                    if dim != "V":
                        bad(f"{w}: as volts, but its unit '{unit}' is {dim}, not a voltage")
                        continue
                    span, got = (ch.out_min, ch.out_max), (lo * f_si + o_si, hi * f_si + o_si)
                    shown = f"{ch.out_min:g}..{ch.out_max:g} V"
                else:
                    want = UNITS.get(ch.unit, (ch.unit,))[0]
                    if dim != want:
                        bad(f"{w}: unit '{unit}' is {dim}, but channel {sm.ref} measures {want}")
                        continue
                    span, got = (ch.eng_min, ch.eng_max), (lo * f_si + o_si, hi * f_si + o_si)
                    shown = f"{ch.eng_min:g}..{ch.eng_max:g} {ch.unit}"
                eps = 1e-9 * max(1.0, abs(span[0]), abs(span[1]))
                if got[0] > span[0] + eps or got[1] < span[1] - eps:
                    bad(f"{w}: its range {lo:g}..{hi:g} {unit} cannot hold channel {sm.ref}'s "
                        f"span {shown}")
                    continue
            v = vsig[sname]
            if f_si != 1.0 or o_si != 0.0:
                v.conversion = BaseConversion.factory(
                    scale=sig.scale * f_si, offset=sig.offset * f_si + o_si,
                    choices=sig.choices, is_float=sig.conversion.is_float)
                v.minimum = None if sig.minimum is None else sig.minimum * f_si + o_si
                v.maximum = None if sig.maximum is None else sig.maximum * f_si + o_si
                v.unit = UNITS[unit][0]
            slo, shi = lo * f_si + o_si, hi * f_si + o_si
            if kind == SignalKind.TICK:
                slo, shi = 0.0, float((1 << sig.length) - 1)
            sd = SignalDef(name=sname, kind=kind, ref=sm.ref, start=sig.start, length=sig.length,
                           signed=bool(sig.is_signed), scale=sig.scale * f_si,
                           offset=sig.offset * f_si + o_si, minimum=slo, maximum=shi,
                           unit=("counts" if carries == "counts" else
                                 "V" if carries == "volts" else UNITS.get(unit, ("-",))[0]),
                           signal=v, carries=carries)
            if kind == SignalKind.CHANNEL:
                try:
                    set_fail(sd, sm.fail, w, choices=sig.choices,
                             is_float=bool(sig.conversion.is_float))
                except HilError as e:
                    bad(str(e))
                    continue
            defs.append(sd)
        # E2E: the scheme's bits must be the named CRC and counter signals
        scheme = None
        if fmap.e2e != "none":
            data_ids = fmap.data_ids if fmap.data_ids is not None else None
            scheme = e2e.scheme(fmap.e2e, msg.frame_id, data_ids)
            need = 2 if fmap.e2e in ("ours", "profile2") else 4
            if msg.length < need:
                bad(f"{where}.e2e: {fmap.e2e} needs at least {need} bytes, the frame has "
                    f"{msg.length}")
            for role, (start, length) in zip(E2E_KINDS, scheme.signals):
                sig = roles.get(role)
                if sig is None:
                    bad(f"{where}.signals: e2e {fmap.e2e} needs the {role} signal mapped "
                        f"({{role: {role}}})")
                    continue
                want = set(range(start, start + length))
                if signal_bits(sig) != want:
                    bad(f"{where}.signals.{sig.name}: the {fmap.e2e} {role} is bits "
                        f"{start}..{start + length - 1}; {section.file.name} puts it elsewhere")
        # the signals the mapping leaves out: sent at their initial value; the multiplexer
        # of a multiplexed frame sends its pages in turn
        mapped = {d.name for d in defs}
        for sig in view.signals:
            if sig.name in mapped or sig.name not in sigs_by_name:
                continue
            if sig.name in fmap.signals:
                continue            # mapped but refused above
            lo, hi = _scaled_range(sig)
            if sig.is_multiplexer:
                pages = sorted({i for s in view.signals for i in (s.multiplexer_ids or ())
                                if s.multiplexer_signal == sig.name})
                defs.append(SignalDef(name=sig.name, kind=SignalKind.MUX, ref=tuple(pages),
                                      start=sig.start, length=sig.length,
                                      signed=bool(sig.is_signed), scale=1.0, offset=0.0,
                                      minimum=lo, maximum=hi, unit="-", signal=sig))
                continue
            # a signal the bench does not use: the sending side (the bench, or the ECU
            # stand-in on a command frame) sends its initial value
            init = (sig.raw_initial * sig.scale + sig.offset if sig.raw_initial is not None
                    else min(max(sig.offset, lo), hi))
            defs.append(SignalDef(name=sig.name, kind=SignalKind.CONST, ref=init, start=sig.start,
                                  length=sig.length, signed=bool(sig.is_signed), scale=sig.scale,
                                  offset=sig.offset, minimum=lo, maximum=hi, unit=sig.unit or "-",
                                  signal=sig))
        if problems is not None and len(problems) > n0:
            continue
        view.refresh()
        # keep the DBC's signal order (the codec and the tables follow it)
        order = {s.name: i for i, s in enumerate(view.signals)}
        defs.sort(key=lambda d: order.get(d.name, 0))
        frames.append(FrameDef(fname, msg.frame_id, direction, float(cyc), msg.length, defs,
                               bool(msg.is_extended_frame), view, is_fd=bool(msg.is_fd),
                               scheme=scheme if scheme is not None else e2e.Scheme(),
                               source_message=msg, watchdog_s=fmap.watchdog_s))
    if not any(f.direction == "command" for f in frames) and not (problems and len(problems)):
        bad(f"{source}: contract.frames: no command frame")
    node = None
    if section.j1939 is not None:
        sa, name_ = section.j1939
        node = j1939.J1939Node(sa, name_)
        for f in frames:
            where = f"{source}: contract.frames.{f.name}"
            if not f.extended:
                bad(f"{where}: a J1939 contract has 29-bit ids only (0x{f.frame_id:X} is 11-bit)")
                continue
            fsa = f.frame_id & 0xFF
            if f.direction == "sensor":
                if fsa != sa:
                    bad(f"{where}: its source address 0x{fsa:02X} is not the bench's "
                        f"(contract.j1939.source_address 0x{sa:02X})")
                    continue
                node.pgns[j1939.pgn_of(f.frame_id)] = f.frame_id
            else:
                if fsa == sa:
                    bad(f"{where}: a command frame from the bench's own source address 0x{sa:02X}")
                da = j1939.destination(f.frame_id)
                if da not in (sa, j1939.GLOBAL):
                    bad(f"{where}: a command frame to address 0x{da:02X}, not to the bench "
                        f"(0x{sa:02X}) or global")
    view_db = Database(messages=[f.message for f in frames], nodes=list(db.nodes))
    view_db.refresh()
    return Contract(name=name, frames=frames, bitrate=int(bitrate), db=view_db,
                    source=str(section.file), data_bitrate=section.data_bitrate, j1939=node,
                    ecu_frames=ecu_frames(db, section, frames, source, bad))


def ecu_frames(db: Database, section: ContractSection, frames: list, source: str,
               bad=None) -> list:
    """Every frame of the DBC the ECU sends: the mapped command frames, and each message
    the mapping does not bind whose sender is not the bench (``bench_node``; without it,
    every message the mapping does not bind), each decoded in the DBC's units by the bridge
    (hil.runtime.ecu_frames). An unbound frame must not share an id number with a mapped
    one (the bench keys its frames by the id)."""
    mapped = {f.name: f for f in frames}
    ids = {f.frame_id: f.name for f in frames}
    out = []
    for msg in db.messages:
        f = mapped.get(msg.name)
        if f is not None:
            if f.direction == "command":
                out.append(EcuFrame(msg.name, msg.frame_id, bool(msg.is_extended_frame),
                                    bool(msg.is_fd), msg.length, f.cycle_ms, msg, f))
            continue
        if msg.name in section.frames or msg.is_container:
            continue                    # mapped but refused (a problem already), or AUTOSAR
        if section.bench_node and section.bench_node in (msg.senders or ()):
            continue                    # the bench's own, not mapped: it does not send it
        if msg.frame_id in ids:
            if bad is not None:
                bad(f"{source}: contract.frames.{ids[msg.frame_id]}: {section.file.name}'s "
                    f"{msg.name} (the ECU's, not mapped) has the same id 0x{msg.frame_id:X}")
            continue
        ids[msg.frame_id] = msg.name
        out.append(EcuFrame(msg.name, msg.frame_id, bool(msg.is_extended_frame),
                            bool(msg.is_fd), msg.length,
                            float(msg.cycle_time) if msg.cycle_time else None, msg, None))
    return out


def data_id_text(scheme) -> str:
    """The E2E data id a frame's CRC covers, as ``hil contract check`` prints it: ours the
    frame id, profile 5 its one id, profile 2 the 16 the counter selects from."""
    if scheme.name == "ours":
        return f", data id 0x{scheme.frame_id & 0xFFFF:04X} (the frame id)"
    if scheme.name == "profile5":
        return f", data id 0x{scheme.data_id:04X}"
    if scheme.name == "profile2":
        ids = scheme.data_ids
        if len(set(ids)) == 1:
            return f", data id 0x{ids[0]:02X} (all 16 counter values)"
        return ", data ids " + " ".join(f"{d:02X}" for d in ids) + " (by counter)"
    return ""


def describe(contract: Contract) -> list[str]:
    """The mapped frame set as text lines (``hil contract check``)."""
    out = []
    for f in sorted(contract.frames, key=lambda f: (f.direction, f.frame_id)):
        idt = f"0x{f.frame_id:08X}" if f.extended else f"0x{f.frame_id:03X}"
        flags = (" ext" if f.extended else "") + (" FD" if f.is_fd else "")
        arrow = "ECU -> bench" if f.direction == "command" else "bench -> ECU"
        wd = f"  watchdog {f.watchdog_s * 1e3:g} ms" if f.watchdog_s is not None else ""
        out.append(f"{f.name:<18} {idt}{flags:<7} {arrow}  {f.dlc:>2} B  {f.cycle_ms:>6g} ms"
                   f"  e2e {f.e2e_scheme.name}{data_id_text(f.e2e_scheme)}{wd}")
        src = {s.name: s for s in (f.source_message or f.message).signals}
        for s in f.signals:
            sig = src.get(s.name)
            order = "Motorola" if sig is not None and sig.byte_order == "big_endian" else "Intel"
            mux = ""
            if sig is not None and sig.multiplexer_ids:
                mux = f" [page {','.join(map(str, sig.multiplexer_ids))}]"
            bind = {"input": f"input {s.ref}", "output": f"output {s.ref}",
                    "channel": f"channel {s.ref} as {s.channel_form}",
                    "const": f"constant {s.ref:g}" if isinstance(s.ref, (int, float)) else "constant",
                    "mux": f"multiplexer, pages {list(s.ref) if s.ref else []}"}.get(s.kind, s.kind)
            unit = f" {sig.unit}" if sig is not None and sig.unit else ""
            scale = (f" x{sig.scale:g}{'+' + format(sig.offset, 'g') if sig.offset else ''}"
                     if sig is not None else "")
            out.append(f"    {s.name:<20} {s.start:>2}|{s.length:<2} {order:<8}{scale}{unit}"
                       f"{mux}  -> {bind}")
    return out


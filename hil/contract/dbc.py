"""The ECU contract: the DBC of a profile, built with cantools from the profile's
``bridge.frames`` section (a declarative frame spec), and ``hil dbc`` that exports it.

Frame spec (YAML, one entry per frame)::

    FL_Cmd:
      id: 0x100
      direction: command        # ECU -> bench; "sensor" is bench -> ECU
      cycle_ms: 1
      dlc: 4                    # default 8
      signals:
        speed_ref: {start: 16, length: 16, signed: true, scale: 0.02, input: speed_ref,
                    min: -471, max: 471, unit: rad/s}

A signal is one of:
- ``input: NAME``: a plant input (command frames), SI, ``scale``/``offset``/``min``/``max``;
- ``output: NAME``: a plant output in SI (sensor frames), e.g. the drive's speed and torque;
- ``channel: NAME``: a transducer channel (hil.config.channels): the signal carries the channel's
  counts (unit "counts", 0..counts_max) or volts (unit "V", 1 mV per bit) as the profile's
  channel chooses, so that the ECU does its own scaling;
- ``role: tick`` (bench cycle counter mod 2^length) or ``role: state`` (0 running, 1 safe).

A channel signal may say what it sends while its channel has failed (``fail:``,
hil.config.schema.FailValue). The keys, kinds and numbers of every frame and signal are
checked when the profile loads (hil.config.schema.FrameSpec, FrameSignalSpec); here what
needs the rig, the channels and the bits.

Every command frame gets the E2E signals ``CRC`` (byte 0) and ``AliveCounter`` (byte 1,
bits 0..3), see hil.contract.e2e. Byte order is little endian (Intel) throughout; ``start`` is the
DBC start bit. Cycle times go into the DBC as ``GenMsgCycleTime``.
"""

from __future__ import annotations

from cantools.database.can import Database, Message, Node, Signal
from cantools.database.conversion import BaseConversion

from hil.config.schema import BridgeSection
from hil.config.channels import build_channels
from hil.contract.busload import check_bus_load
from hil.contract.external import external_contract
from hil.contract.model import SENSOR_KINDS, Contract, FrameDef, SignalDef, SignalKind, set_fail
from hil.errors import HilError

NODE_ECU = "ECU"
NODE_BENCH = "BENCH"


def _channel_layout(where: str, ch, length: int) -> tuple[float, float, float, str]:
    """(scale, min, max, unit) of a signal that carries a transducer channel."""
    enc = getattr(ch, "encoding", "counts")
    if enc == "counts":
        cmax = int(getattr(ch, "counts_max"))
        if cmax > (1 << length) - 1:
            raise HilError(f"{where}: length: {length} bits cannot hold {cmax} counts")
        return 1.0, 0.0, float(cmax), "counts"
    if enc == "volts":
        vmin = float(getattr(ch, "out_min", 0.0) or 0.0)
        vmax = getattr(ch, "out_max", None)
        scale = 0.001
        signed = vmin < 0
        rlo = -(1 << (length - 1)) if signed else 0
        rhi = (1 << (length - 1)) - 1 if signed else (1 << length) - 1
        vmax = rhi * scale if vmax is None else float(vmax)
        if vmax > rhi * scale + 1e-9 or vmin < rlo * scale - 1e-9:
            raise HilError(f"{where}: length: {length} bits at 1 mV cannot hold {vmin}..{vmax} V")
        return scale, vmin, vmax, "V"
    raise HilError(f"{where}: channel encoding {enc!r} is neither counts nor volts")


def build_contract(name: str, bridge: BridgeSection | dict, *, inputs, outputs, channels: dict | None,
                   source: str = "profile") -> Contract:
    """Build the frame set and its cantools database from the checked ``bridge:`` section
    (``Profile.bridge``; a raw mapping is checked first, hil.config.schema)."""
    b = bridge if isinstance(bridge, BridgeSection) else BridgeSection.parse(bridge, source)
    if b.frames is None:
        raise HilError(f"{source}: bridge.frames: missing (the DBC frame spec)")
    specs = b.frames
    if not specs:
        raise HilError(f"{source}: bridge.frames: no frame")
    bitrate = b.bitrate
    frames: list[FrameDef] = []
    messages: list[Message] = []
    seen_ids: dict[int, str] = {}
    for fname, spec in specs.items():
        # the keys, kinds and numbers were checked when the section was read
        # (hil.config.schema.FrameSpec); here what needs the rig, the channels and the bits
        where = f"{source}: bridge.frames.{fname}"
        fid = spec.frame_id
        extended = bool(spec.extended if spec.extended is not None else fid > 0x7FF)
        if not extended and fid > 0x7FF:
            raise HilError(f"{where}.id: 0x{fid:X} does not fit an 11-bit id (extended: false)")
        if fid in seen_ids:
            raise HilError(f"{where}.id: 0x{fid:X} already used by {seen_ids[fid]}")
        seen_ids[fid] = fname
        direction = spec.direction
        cycle_ms = float(spec.cycle_ms)
        wd_ms = spec.watchdog_ms
        if wd_ms is not None and direction != "command":
            raise HilError(f"{where}.watchdog_ms: only a command frame has a watchdog")
        dlc = spec.dlc
        sigs: list[SignalDef] = []
        if direction == "command":
            sigs.append(SignalDef(name="CRC", kind=SignalKind.CRC, ref=None, start=0, length=8,
                                  signed=False, scale=1.0, offset=0.0, minimum=0, maximum=255,
                                  unit=""))
            sigs.append(SignalDef(name="AliveCounter", kind=SignalKind.COUNTER, ref=None, start=8,
                                  length=4, signed=False, scale=1.0, offset=0.0, minimum=0,
                                  maximum=15, unit=""))
        for sname, s in (spec.signals or {}).items():
            w = f"{where}.signals.{sname}"
            kind, ref = s.kind
            if kind == SignalKind.INPUT and direction != "command":
                raise HilError(f"{w}: a plant input belongs in a command frame")
            if kind in SENSOR_KINDS and direction != "sensor":
                raise HilError(f"{w}: {kind} signals belong in a sensor frame")
            if kind == SignalKind.INPUT and ref not in inputs:
                raise HilError(f"{w}.input: {ref!r} is not an input of the rig ({', '.join(inputs)})")
            if kind == SignalKind.OUTPUT and ref not in outputs:
                raise HilError(f"{w}.output: {ref!r} is not an output of the rig")
            start, length = s.start, s.length
            if start + length > 8 * dlc:
                raise HilError(f"{w}: start {start} / length {length} do not fit in {dlc} bytes")
            signed = s.signed
            scale = float(s.scale)
            offset = float(s.offset)
            unit = str(s.unit if s.unit is not None else "-")
            if kind == SignalKind.CHANNEL:
                if channels is None or ref not in channels:
                    raise HilError(f"{w}.channel: {ref!r} is not a transducer channel of the profile")
                scale, lo, hi, unit = _channel_layout(w, channels[ref], length)
                signed = lo < 0          # volts of a bipolar channel (-1..1 drive signals)
                offset = 0.0
            elif kind in (SignalKind.TICK, SignalKind.STATE):
                lo, hi, unit = 0.0, float((1 << length) - 1), "-"
                scale, offset = 1.0, 0.0
            else:
                for what, x in (("min", s.minimum), ("max", s.maximum)):
                    if x is None:
                        raise HilError(f"{w}.{what}: missing (the signal's range)")
                lo, hi = float(s.minimum), float(s.maximum)
                if not lo < hi:
                    raise HilError(f"{w}: min {lo} must be below max {hi}")
            sd = SignalDef(name=sname, kind=kind, ref=ref, start=start, length=length,
                           signed=signed, scale=scale, offset=offset, minimum=lo, maximum=hi,
                           unit=unit)
            rlo, rhi = sd.raw_limits()
            if (lo - offset) / scale < rlo - 1e-6 or (hi - offset) / scale > rhi + 1e-6:
                raise HilError(f"{w}: range {lo}..{hi} {unit} does not fit {length} bits at scale {scale}")
            if kind == SignalKind.CHANNEL:
                set_fail(sd, s.fail, w)
            sigs.append(sd)
        # overlap check
        used = [0] * (8 * dlc)
        for sd in sigs:
            for b in range(sd.start, sd.start + sd.length):
                if used[b]:
                    raise HilError(f"{where}.signals.{sd.name}: bit {b} overlaps another signal")
                used[b] = 1
        sender, receiver = (NODE_ECU, NODE_BENCH) if direction == "command" else (NODE_BENCH, NODE_ECU)
        csigs = []
        for sd in sigs:
            choices = {0: "running", 1: "safe_state"} if sd.kind == SignalKind.STATE else None
            conv = BaseConversion.factory(scale=sd.scale, offset=sd.offset, choices=choices,
                                          is_float=False)
            sd.signal = Signal(sd.name, sd.start, sd.length, "little_endian", sd.signed,
                               conversion=conv, minimum=sd.minimum, maximum=sd.maximum,
                               unit=sd.unit, receivers=[receiver],
                               comment=(f"{sd.kind}: {sd.ref}" if sd.ref else sd.kind))
            csigs.append(sd.signal)
        msg = Message(frame_id=fid, name=fname, length=dlc, signals=csigs, senders=[sender],
                      cycle_time=int(round(cycle_ms)) if float(cycle_ms).is_integer() else None,
                      is_extended_frame=extended,
                      comment=f"{direction}; cycle {cycle_ms:g} ms"
                              + ("; E2E: CRC-8/SAE-J1850 byte 0, alive counter byte 1 bits 0-3" if direction == "command" else ""))
        messages.append(msg)
        frames.append(FrameDef(fname, fid, direction, cycle_ms, dlc, sigs, extended, msg,
                               watchdog_s=None if wd_ms is None else wd_ms * 1e-3))
    if not any(f.direction == "command" for f in frames):
        raise HilError(f"{source}: bridge.frames: no command frame")
    db = Database(messages=messages, nodes=[Node(NODE_ECU), Node(NODE_BENCH)])
    db.refresh()
    return Contract(name=name, frames=frames, bitrate=int(bitrate), db=db)


def profile_channels(profile):
    """The profile's transducer channels (hil.config.channels: ``{name: AnalogChannel}``)."""
    return build_channels(profile)


def contract_for(profile, channels=None, warn=print, problems: list | None = None) -> Contract:
    """The profile's contract: the external one of its ``contract:`` section (the ECU's DBC
    and the mapping, hil.contract.external) or ours, built from ``bridge.frames``.
    ``problems``: a list collects every problem of an external contract instead of raising
    the first."""
    if channels is None:
        channels = profile_channels(profile)
    if profile.contract is not None:
        c = external_contract(profile.name, profile.contract, inputs=profile.model.inputs,
                              outputs=profile.model.outputs, channels=channels,
                              bitrate=profile.bridge.bitrate, period_s=profile.bridge.period_s,
                              source=str(profile.path), problems=problems)
    else:
        c = build_contract(profile.name, profile.bridge, inputs=profile.model.inputs,
                           outputs=profile.model.outputs, channels=channels,
                           source=str(profile.path))
    check_bus_load(c.bus_load(), str(profile.path), warn=warn)
    return c


def contract_warnings(c: Contract, prof, channels) -> list[str]:
    """What ``hil contract check`` warns about (a contract that loads but cannot do what a
    test needs), one line each: a plant input that no command frame maps (it stays at its
    safe value: the valve can never open); no sensor frame with a tick (the ECU cannot tell
    the bench's cycle; the reference controller refuses it); a channel signal carried as
    volts whose range cannot carry the transducer's fault levels (an open wire's bias
    voltage, a short to the supply), which the bench then sends as the range's end, so the
    ECU cannot see the fault."""
    src = str(prof.path)
    out = []
    mapped = {s.ref for f in c.commands for s in f.by_kind(SignalKind.INPUT)}
    safe = dict(zip(prof.model.inputs, prof.model.safe_inputs))
    for name in prof.model.inputs:
        if name not in mapped:
            out.append(f"hil: warning: {src}: plant input {name}: no command frame maps it; "
                       f"it stays at its safe value {float(safe.get(name, 0.0)):g} all run "
                       f"(the ECU can never move it)")
    if c.sensors and not any(f.by_kind(SignalKind.TICK) for f in c.sensors):
        out.append(f"hil: warning: {src}: no sensor frame carries the bench tick (role: tick): "
                   f"the ECU cannot tell which bench cycle a frame is of, and the reference "
                   f"controller cannot run on this contract")
    for f in c.sensors:
        for s in f.by_kind(SignalKind.CHANNEL):
            if s.channel_form != "volts":
                continue
            ch = (channels or {}).get(s.ref)
            levels = [("an open wire", getattr(ch, "open_wire_volts", None)),
                      ("a short to the supply", getattr(ch, "supply", None))]
            for what, v in levels:
                if v is None or s.minimum - 1e-9 <= v <= s.maximum + 1e-9:
                    continue
                end = s.minimum if v < s.minimum else s.maximum
                # what the channel's own detection makes of the level and of the range's end
                want, got = ch.classify(v), ch.classify(end)
                if got == want:
                    continue            # the end reads as the same fault (a short: over range)
                seen = (f"a good reading ({ch.from_volts(end):g} {ch.unit}): the fault is hidden"
                        if got is None else f"{got}, not {want}")
                out.append(f"hil: warning: {src}: {f.name}.{s.name}: its range "
                           f"{s.minimum:g}..{s.maximum:g} V cannot carry {what} of channel "
                           f"{s.ref} ({v:g} V): it is sent as {end:g} V, which the ECU reads as "
                           f"{seen}")
    return out


def ecu_frames_lines(c: Contract) -> list[str]:
    """The ECU's frames (every frame it sends that the DBC describes) with their share of
    the bus load at ``bridge.bitrate`` (``hil contract check``)."""
    full = c.bus_load(ecu_own=True)
    share = {r["frame"]: r["bits_per_s"] for r in full.rows}
    out = [f"the ECU's frames (each decoded in the DBC's units, on /ecu/<frame>):"]
    for e in c.ecu_frames:
        idt = f"0x{e.frame_id:08X}" if e.extended else f"0x{e.frame_id:03X}"
        what = "command, mapped" if e.command is not None else "the ECU's own, not mapped"
        cyc = f"{e.cycle_ms:g} ms" if e.cycle_ms else "no cycle time"
        bps = share.get(e.name)
        load = (f"{bps / 1e3:8.2f} kbit/s, {100 * bps / full.bitrate:.2f} % of the bus"
                if bps is not None else "load unknown (no cycle time)")
        out.append(f"    {e.name:<18} {idt}{' FD' if e.is_fd else ''}  {e.dlc:>2} B  {cyc:>9}  "
                   f"{what:<26} {load}; signals {', '.join(e.signal_names)}")
    if c.ecu_own:
        out.append(f"with the ECU's own frames: {full.summary()}")
    return out

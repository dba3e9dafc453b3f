"""The ECU contract: CRC-8/SAE-J1850 and the alive counter, bus-load arithmetic against a
hand computation, and the DBC round trip of every signal of every profile."""

from __future__ import annotations

import math

import cantools
import pytest
import yaml

from hil.contract import e2e
from hil.contract.busload import bus_load, check_bus_load, frame_bits
from hil.contract.dbc import build_contract
from hil.contract.model import E2E_KINDS, SignalKind
from hil.errors import HilError
from hil.profiles import PROFILE_DIR

import bridge_tiny


# ---------------------------------------------------------------- E2E
def test_crc8_sae_j1850_check_value():
    # the catalogue check value of CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF)
    assert e2e.crc8_sae_j1850(b"123456789") == 0x4B
    assert e2e.crc8_sae_j1850(b"") == 0x00          # init 0xFF xor 0xFF
    # bitwise reference implementation, independent of the table
    def slow(data):
        c = 0xFF
        for b in data:
            c ^= b
            for _ in range(8):
                c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        return c ^ 0xFF
    for data in (b"\x00", b"\xff" * 8, bytes(range(7)), b"HIL bench"):
        assert e2e.crc8_sae_j1850(data) == slow(data)


def test_frame_crc_covers_id_and_payload():
    p = bytearray(b"\x00\x05\x10\x27")
    e2e.protect(0x100, p, 5)
    assert e2e.crc_ok(0x100, p)
    assert not e2e.crc_ok(0x101, p)                  # same payload under another id
    for i in range(1, 4):
        for bit in range(8):
            q = bytearray(p)
            q[i] ^= 1 << bit
            assert not e2e.crc_ok(0x100, q), (i, bit)  # every single-bit error is caught
    assert e2e.counter_of(p) == 5


def test_counter_check_sequence():
    c = e2e.CounterCheck(max_delta=1)
    assert c.check(7) == "resync"
    assert [c.check(n % 16) for n in range(8, 8 + 20)] == ["ok"] * 20
    last = 27 % 16
    assert c.check(last) == "stale"
    assert c.check((last + 3) % 16) == "jump"
    assert c.check((last + 4) % 16) == "ok"          # re-synchronised after the jump
    c.reset()
    assert c.check(0) == "resync"
    c2 = e2e.CounterCheck(max_delta=2)
    c2.check(0)
    assert c2.check(2) == "ok" and c2.check(5) == "jump"


def test_sender_increments_and_wraps():
    s = e2e.Sender(0x110)
    seen = []
    for _ in range(20):
        p = s.protect(bytearray(8))
        assert e2e.crc_ok(0x110, p)
        seen.append(e2e.counter_of(p))
    assert seen == [n % 16 for n in range(20)]


# ---------------------------------------------------------------- bus load
def test_frame_bits_hand_computation():
    # standard id, 8 bytes: 64 data + 47 overhead + floor((34 + 64 - 1) / 4) = 24 stuff bits
    assert frame_bits(8) == 64 + 47 + 24 == 135
    # 4 bytes: 32 + 47 + floor(65 / 4) = 16
    assert frame_bits(4) == 32 + 47 + 16 == 95
    # 0 bytes: 47 + floor(33 / 4) = 8
    assert frame_bits(0) == 55
    # extended id, 8 bytes: 64 + 67 + floor((54 + 64 - 1) / 4) = 29
    assert frame_bits(8, extended=True) == 64 + 67 + 29 == 160


def test_bus_load_hand_computation_and_limits():
    # the tiny contract: a 4-byte command and an 8-byte sensor frame each 1 ms, an 8-byte
    # frame each 10 ms: (95 + 135) * 1000 + 135 * 100 = 243500 bit/s
    c = bridge_tiny.contract()
    bl = c.bus_load()
    assert bl.bits_per_s == pytest.approx(243500.0)
    assert bl.frames_per_s == pytest.approx(2100.0)
    assert bl.load == pytest.approx(243500 / 500000)   # 48.7 %: no warning
    assert bl.verdict == "ok"
    warned = []
    check_bus_load(bus_load([("a", 8, False, 1e-3)] * 2, 500000), "x", warn=warned.append)
    assert warned and "54.0 %" in warned[0]             # 270 kbit/s of 500: warn
    with pytest.raises(HilError, match="above the 80 % limit"):
        check_bus_load(bus_load([("a", 8, False, 1e-3)] * 3, 500000), "x", warn=None)  # 81 %
    assert bus_load([("a", 8, False, 1e-3)] * 3, 1000000).verdict == "ok"   # 40.5 %


# ---------------------------------------------------------------- DBC
def _profile_contract(name):
    """The contract of a shipped profile, built from its YAML without the plant."""
    path = PROFILE_DIR / f"{name}.yaml"
    raw = yaml.safe_load(path.read_text())
    bridge = raw.get("bridge")
    assert bridge, f"{name}.yaml has no bridge section"
    try:
        from hil.config.channels import build_channels_from_raw
        channels = build_channels_from_raw(raw, path)
    except ImportError:
        channels = {}
    refs = {"input": set(), "output": set()}
    for f in bridge["frames"].values():
        for s in f["signals"].values():
            for k in refs:
                if k in s:
                    refs[k].add(s[k])
    return build_contract(name, bridge, inputs=tuple(sorted(refs["input"])),
                          outputs=tuple(sorted(refs["output"])), channels=channels,
                          source=str(path))


@pytest.mark.parametrize("name", ["tiny", "forklift", "wheel_loader"])
def test_dbc_round_trip_every_signal(name):
    c = bridge_tiny.contract() if name == "tiny" else _profile_contract(name)
    text = c.dbc_text()
    db = cantools.database.load_string(text, "dbc")
    assert len(db.messages) == len(c.frames)
    n_checked = 0
    for f in c.frames:
        m = db.get_message_by_frame_id(f.frame_id)
        assert m.name == f.name and m.length == f.dlc
        assert m.cycle_time == int(f.cycle_ms)
        assert m.senders == (["ECU"] if f.direction == "command" else ["BENCH"])
        for sd in f.signals:
            s = m.get_signal_by_name(sd.name)
            assert (s.start, s.length, s.is_signed) == (sd.start, sd.length, sd.signed)
            assert s.scale == pytest.approx(sd.scale) and s.offset == pytest.approx(sd.offset)
            assert s.minimum == pytest.approx(sd.minimum) and s.maximum == pytest.approx(sd.maximum)
            assert (s.unit or "") == (sd.unit or "")
        # round trip through the re-read DBC: min, max and an interior value of every
        # signal, each alone (others at their minimum), to within half a step
        for sd in f.signals:
            for frac in (0.0, 1.0, 0.37):
                vals = {o.name: o.minimum for o in f.signals}
                v = sd.minimum + frac * (sd.maximum - sd.minimum)
                vals[sd.name] = v
                data = f.message.encode(vals, scaling=True, padding=False, strict=True)
                dec = m.decode(data, decode_choices=False)
                assert dec[sd.name] == pytest.approx(v, abs=sd.scale / 2 + 1e-12), (f.name, sd.name, v)
                n_checked += 1
    assert n_checked >= 9


@pytest.mark.parametrize("name", ["tiny", "forklift", "wheel_loader"])
def test_precompiled_codec_equals_cantools_on_every_signal(name):
    """hil.contract.dbc.FrameCodec (what the bridge's cycle uses) against cantools itself: the same
    bytes from encode and the same values (and types) from decode, for every signal of
    every frame at its minimum, maximum, zero where in range, one raw step from each end,
    values that round half-way and random values; and random payloads decoded bit for
    bit, including the signed signals' negative range and every unused bit set."""
    import random
    rng = random.Random(12345)
    c = bridge_tiny.contract() if name == "tiny" else _profile_contract(name)
    db = cantools.database.load_string(c.dbc_text(), "dbc")     # the exported contract
    n_enc = n_dec = 0
    for f in c.frames:
        codec = f.codec
        assert codec.fast, f.name           # every frame of these profiles is Intel integer
        reread = db.get_message_by_frame_id(f.frame_id)
        for sd in f.signals:
            step = sd.scale
            cands = [sd.minimum, sd.maximum, sd.minimum + step, sd.maximum - step,
                     sd.minimum + 2.5 * step, sd.minimum + 0.5 * step,
                     sd.minimum + (sd.maximum - sd.minimum) * 0.37]
            if sd.minimum <= 0.0 <= sd.maximum:
                cands += [0.0, 0, -0.5 * step if sd.minimum < 0 else 0.5 * step]
            cands += [rng.uniform(sd.minimum, sd.maximum) for _ in range(20)]
            if sd.scale == 1.0:
                cands += [int(sd.minimum), int(sd.maximum), rng.randint(int(sd.minimum), int(sd.maximum))]
            for v in [x for x in cands if sd.minimum <= x <= sd.maximum]:
                vals = {o.name: rng.uniform(o.minimum, o.maximum) for o in f.signals}
                vals[sd.name] = v
                want = f.message.encode(vals, scaling=True, padding=False, strict=False)
                got = codec.encode(vals)
                assert got == want, (f.name, sd.name, v, got.hex(), want.hex())
                n_enc += 1
        for _ in range(300):
            data = bytes(rng.randrange(256) for _ in range(f.dlc))
            for payload in (data, bytes(f.dlc), b"\xff" * f.dlc):
                want = f.message.decode(payload, decode_choices=False, scaling=True)
                got = codec.decode(payload)
                assert got == want and list(got) == list(want), (f.name, payload.hex())
                assert [type(x) for x in got.values()] == [type(x) for x in want.values()]
                assert got == reread.decode(payload, decode_choices=False, scaling=True)
                n_dec += 1
        # the bridge's input-only decode plan gives the same values as the full decode
        names = [s.name for s in f.signals if s.kind == SignalKind.INPUT]
        if names:
            plan = codec.decoder(names)
            for _ in range(200):
                data = bytes(rng.randrange(256) for _ in range(f.dlc))
                n = int.from_bytes(data, "little")
                full = f.message.decode(data, decode_choices=False, scaling=True)
                for (nm, start, mask, sign, fn) in plan:
                    r = (n >> start) & mask
                    r = r - (mask + 1) if r & sign else r
                    assert (r if fn is None else fn(r, False)) == full[nm]
    assert n_enc > 100 and n_dec > 100


def test_precompiled_codec_hands_what_it_cannot_express_to_cantools():
    """Out-of-range raw values, a wrong payload length: cantools' own result or error."""
    c = bridge_tiny.contract()
    f = c.sensors[0]
    s0 = f.signals[0]
    vals = {o.name: o.minimum for o in f.signals}
    vals[s0.name] = s0.maximum * 4 + 10            # does not fit its bits
    try:
        want = f.message.encode(vals, scaling=True, padding=False, strict=False)
    except Exception as e:
        with pytest.raises(type(e)):
            f.codec.encode(vals)
    else:
        assert f.codec.encode(vals) == want
    short = bytes(f.dlc - 1)
    with pytest.raises(cantools.database.DecodeError):
        f.codec.decode(short)


def test_command_frames_carry_crc_and_counter():
    c = bridge_tiny.contract()
    (cmd,) = c.commands
    names = [s.name for s in cmd.signals]
    assert names[:2] == ["CRC", "AliveCounter"]
    crc, cnt = cmd.signals[0], cmd.signals[1]
    assert (crc.start, crc.length) == (0, 8) and (cnt.start, cnt.length) == (8, 4)
    for s in c.sensors:
        assert not any(x.kind in E2E_KINDS for x in s.signals)


def test_bad_spec_one_line_errors():
    import copy
    b = copy.deepcopy(bridge_tiny.BRIDGE)
    b["frames"]["T_Sens"]["signals"]["speed"]["start"] = 10          # bits 10..25 hit x_fork at 16
    with pytest.raises(HilError, match=r"T_Sens.signals.x_fork: bit 16 overlaps"):
        build_contract("t", b, inputs=bridge_tiny.MODEL.inputs, outputs=bridge_tiny.MODEL.outputs, channels=None)
    b = copy.deepcopy(bridge_tiny.BRIDGE)
    b["frames"]["T_Cmd"]["signals"]["speed_ref"]["input"] = "nonsense"
    with pytest.raises(HilError, match=r"speed_ref.input: 'nonsense' is not an input"):
        build_contract("t", b, inputs=bridge_tiny.MODEL.inputs, outputs=bridge_tiny.MODEL.outputs, channels=None)
    b = copy.deepcopy(bridge_tiny.BRIDGE)
    b["frames"]["T_Cmd"]["signals"]["speed_ref"]["max"] = 1000      # 16 bits at 0.02: max 655.34
    with pytest.raises(HilError, match="does not fit 16 bits"):
        build_contract("t", b, inputs=bridge_tiny.MODEL.inputs, outputs=bridge_tiny.MODEL.outputs, channels=None)


@pytest.mark.parametrize("name", ["forklift", "wheel_loader", "crane"])
def test_shipped_dbc_matches_the_profile(name):
    """profiles/NAME.dbc (for the ECU team) is what the bridge builds from the profile;
    after a change to the frames or the channels' encoding: hil dbc --profile NAME -o it."""
    c = _profile_contract(name)
    shipped = cantools.database.load_file(str(PROFILE_DIR / f"{name}.dbc"))
    assert sorted(m.frame_id for m in shipped.messages) == sorted(f.frame_id for f in c.frames)
    for f in c.frames:
        m = shipped.get_message_by_frame_id(f.frame_id)
        assert (m.name, m.length, m.cycle_time) == (f.name, f.dlc, int(f.cycle_ms)), \
            f"{name}.dbc is stale: regenerate with hil dbc --profile {name} -o profiles/{name}.dbc"
        got = {(s.name, s.start, s.length, s.is_signed, s.scale, s.offset, s.minimum, s.maximum, s.unit or "")
               for s in m.signals}
        want = {(s.name, s.start, s.length, s.signed, s.scale, s.offset, s.minimum, s.maximum, s.unit or "")
                for s in f.signals}
        assert got == want, f"{name}.dbc is stale: regenerate with hil dbc --profile {name} -o profiles/{name}.dbc"


@pytest.mark.parametrize("name", ["forklift", "wheel_loader"])
def test_bridge_sensor_frames_equal_cantools_of_the_channels(name):
    """The cycle encodes each sensor frame with the precompiled FrameCodec, from the
    values it fills in per signal. Its bytes must be cantools' encoding of the values an independent reference computes:
    a copy of each transducer channel fed the same plant outputs, the tick and the bench
    state, clamped to the DBC range. Plant outputs within, at and beyond the channels'
    ranges, and NaN."""
    import copy
    import random
    import uuid

    import can
    import numpy as np

    from hil.runtime.run import open_bench
    from hil.runtime.spec import RunSpec

    chan = uuid.uuid4().hex
    peer = can.Bus(interface="virtual", channel=chan)
    with open_bench(RunSpec.from_profile(name, bus="virtual", channel=chan, mode="fast")) as run, peer:
        br, c, channels = run.bridge, run.contract, run.channels
        ref_ch = copy.deepcopy(channels)       # same seeds, same state: the reference
        assert all(f.codec.fast for f in c.sensors), "every frame is packed by the codec itself"
        outs = br.model.outputs
        rng = random.Random(7)
        y = np.array(br.plant.y, dtype=float)
        n_frames = clamped = 0
        dt = br.period_s
        for k in range(400):
            for name_ch, ch in channels.items():
                span = ch.eng_max - ch.eng_min
                pick = rng.random()
                y[outs.index(name_ch)] = (math.nan if pick < 0.03 else
                                          ch.eng_max + 0.2 * span if pick < 0.08 else
                                          ch.eng_min - 0.2 * span if pick < 0.13 else
                                          ch.eng_max if pick < 0.16 else
                                          rng.uniform(ch.eng_min, ch.eng_max))
            br._send_sensors(k, y, 0, dt)
            conv = {n: (ch.to_counts if ch.encoding == "counts" else ch.to_volts)(
                        float(y[outs.index(n)]), dt)
                    for n, ch in ref_ch.items() if n in br.chan_used}
            for f in c.sensors:
                vals = {}
                for s in f.signals:
                    v = {"channel": lambda: conv[s.ref], "output": lambda: float(y[outs.index(s.ref)]),
                         "tick": lambda: k & int(s.maximum)}.get(s.kind, lambda: br.state)()
                    if not (s.minimum <= v <= s.maximum):
                        v = s.maximum if (v != v or v > s.maximum) else s.minimum
                        clamped += 1
                    vals[s.name] = v
                msg = peer.recv(1.0)
                assert msg is not None and msg.arbitration_id == f.frame_id
                want = f.message.encode(vals, scaling=True, padding=False, strict=False)
                assert bytes(msg.data) == want, (f.name, k, vals, bytes(msg.data).hex(), want.hex())
                n_frames += 1
        assert n_frames == 400 * len(c.sensors)
        assert br.sensor_clamped == clamped


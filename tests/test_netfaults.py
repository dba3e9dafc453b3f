"""Network faults on the bench's own frames (hil.runtime.netfaults): what each does to the
frames on the wire, cycle by cycle, its bounds, its events; through the control path.

The bench runs the forklift on tests/profiles/forklift_net.yaml (its sensor frames
E2E-protected: HIL_LIFT CRC-8 SAE J1850, HIL_DRIVE AUTOSAR profile 5; 10 ms frames), one
cycle at a time (``step_cycle``), on python-can's virtual bus, with a listener that checks
each frame as the ECU would (hil.contract.endpoint)."""

from __future__ import annotations

import json
import threading
import uuid
from pathlib import Path

import can
import pytest

from hil.cli import build_parser
from hil.commands.ctl import cmd_ctl
from hil.profiles import load_profile
from hil.contract.dbc import contract_for, profile_channels
from hil.contract.endpoint import Endpoint
from hil.errors import HilError
from hil.runtime.bridge import Bridge
from hil.runtime.bus import BusConfig, ManagedBus
from hil.runtime.control import Control, ControlServer
from hil.runtime.restbus import Restbus
from hil.runtime.spec import RunSpec

NET = Path(__file__).resolve().parent / "profiles" / "forklift_net.yaml"
LIFT, DRIVE = 0x3A0, 0x3A1


class Bench:
    def __init__(self, duration_s=None):
        self.prof = load_profile(str(NET))
        self.channels = profile_channels(self.prof)
        self.contract = contract_for(self.prof, channels=self.channels, warn=None)
        chan = f"nf-{uuid.uuid4().hex[:8]}"
        self.bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}))
        self.bus.open()
        self.br = Bridge(self.contract, self.prof.make_plant(),
                         RunSpec.from_profile(self.prof, mode="fast", realtime_setup=False),
                         self.bus, channels=self.channels)
        self.ctl = Control(self.br.port, history_s=0, run_s=duration_s)
        self.rx = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
        self.ep = {f.frame_id: Endpoint(f) for f in self.contract.sensors}

    def req(self, **msg):
        r = self.ctl.submit(msg)
        return r

    def step(self, n=1):
        """n cycles; the frames each sent: [(k, msg), ...]."""
        out = []
        for _ in range(n):
            k = self.br.pacer.k
            self.br.step_cycle(self.ctl)
            out += [(k, m) for m in iter(lambda: self.rx.recv(0), None)]
        return out

    def close(self):
        self.rx.shutdown()
        self.bus.close()


@pytest.fixture
def bench():
    b = Bench()
    yield b
    b.close()


def lift(frames):
    return [(k, m) for k, m in frames if m.arbitration_id == LIFT]


def test_drop_n_frames_then_the_frame_comes_back_with_its_counter_moved_on(bench):
    bench.step(20)
    r = bench.req(op="net_fault", frame="HIL_LIFT", kind="drop", count=3)
    got = lift(bench.step(60))
    assert r.ack["ok"] and r.ack["k"] == 20
    ks = [k for k, _ in got]
    # 10 ms frames at cycles 0, 10, 20, ...: 20, 30, 40 lost, 50 the next one
    assert ks[:2] == [50, 60], ks
    ctrs = [m.data[1] & 0x0F for _, m in got[:2]]
    assert ctrs[1] - ctrs[0] == 1
    ep = bench.ep[LIFT]
    assert ep.receive(got[0][1].data) == "resync" and ep.receive(got[1][1].data) is None
    evs = [e for e in bench.br.events if e["kind"].startswith("net_fault")]
    assert [(e["kind"], e["k"]) for e in evs] == [("net_fault", 20), ("net_fault_end", 41)]
    assert evs[1]["why"] == "count" and evs[1]["frames_touched"] == 3


def test_drop_for_a_time(bench):
    bench.step(5)
    bench.req(op="net_fault", frame="HIL_DRIVE", kind="drop", seconds=0.1)
    got = [k for k, m in bench.step(200) if m.arbitration_id == DRIVE]
    assert 100 not in got and 10 not in got and 110 in got and 0 not in got
    assert [k for k in got if k < 120] == [110]
    end = [e for e in bench.br.events if e["kind"] == "net_fault_end"]
    assert end and end[0]["why"] == "time" and end[0]["k"] == 105


def test_crc_corrupted_frames_fail_their_check_and_the_next_ones_pass(bench):
    bench.step(10)
    bench.req(op="net_fault", frame="HIL_DRIVE", kind="crc", count=2)
    got = [m for k, m in bench.step(50) if m.arbitration_id == DRIVE]
    ep = Endpoint(bench.contract.frame("HIL_DRIVE"))
    verdicts = [ep.receive(m.data) for m in got]
    assert verdicts == ["crc", "crc", "resync", None, None], verdicts


def test_counter_freeze_and_jump(bench):
    bench.step(10)
    bench.req(op="net_fault", frame="HIL_LIFT", kind="counter_freeze", count=3)
    got = [m for _, m in lift(bench.step(60))]
    ctr = [m.data[1] & 0x0F for m in got]
    assert ctr[0] == ctr[1] == ctr[2] and ctr[3] == (ctr[2] + 1) % 16, ctr
    ep = Endpoint(bench.contract.frame("HIL_LIFT"))
    assert [ep.receive(m.data) for m in got] == ["resync", "counter_stale", "counter_stale",
                                                 None, None, None]
    bench.req(op="net_fault", frame="HIL_LIFT", kind="counter_jump", value=5)
    got = [m for _, m in lift(bench.step(30))]
    assert [ep.receive(m.data) for m in got] == ["counter_jump", None, None]
    assert (got[0].data[1] - ctr[-1]) % 16 == 5


def test_stale_data_keeps_the_values_and_runs_the_tick_and_counter(bench):
    bench.br.forced[0] = 200.0          # the pump turns: the motor speed changes each frame
    bench.br.forced[1] = 1.0
    bench.step(100)
    bench.req(op="net_fault", frame="HIL_DRIVE", kind="stale", seconds=0.2)
    got = [(k, m) for k, m in bench.step(300) if m.arbitration_id == DRIVE]
    ep = Endpoint(bench.contract.frame("HIL_DRIVE"))
    assert ep.receive(got[0][1].data) == "resync"
    vals = {}
    for k, m in got[1:]:
        assert ep.receive(m.data) is None           # every check passes: counter and CRC
        vals[k] = dict(ep.values)
    stale = [v for k, v in vals.items() if k < 300]
    assert len(stale) == 19 and all(v == stale[0] for v in stale)   # 0.2 s: frozen
    assert vals[300]["PumpPress"] != stale[0]["PumpPress"]          # then moving again
    assert vals[310]["PumpPress"] != vals[300]["PumpPress"]


def test_delay_jitter_and_cycle_change_the_timing(bench):
    bench.step(10)
    bench.req(op="net_fault", frame="HIL_LIFT", kind="delay", value="3 ms", count=2)
    ks = [k for k, _ in lift(bench.step(40))]
    assert ks == [13, 23, 30, 40], ks
    bench.req(op="net_fault", frame="HIL_LIFT", kind="cycle", value=0.025, seconds=0.1)
    ks = [k for k, _ in lift(bench.step(120))]
    assert ks[:4] == [50, 75, 100, 125], ks
    bench.req(op="net_fault", frame="HIL_LIFT", kind="jitter", value=0.008, seconds=0.5, seed=3)
    got = lift(bench.step(600))
    ks = [k for k, _ in got]
    offs = [k % 10 for k in ks if k < 670]
    assert len(set(offs)) > 3 and max(offs) <= 8 and ks == sorted(ks)
    ep = Endpoint(bench.contract.frame("HIL_LIFT"))
    assert [ep.receive(m.data) for _, m in got][1:] == [None] * (len(got) - 1)   # in order


def test_dlc_id_type_fd_and_burst_on_the_wire(bench):
    bench.step(10)
    bench.req(op="net_fault", frame="HIL_LIFT", kind="dlc", value=6, count=1)
    bench.req(op="net_fault", frame="HIL_DRIVE", kind="id_type", count=1)
    got = bench.step(10)
    m = dict((x.arbitration_id, x) for _, x in got)
    assert len(m[LIFT].data) == 6 and m[DRIVE].is_extended_id
    ep = Endpoint(bench.contract.frame("HIL_LIFT"))
    assert ep.receive(m[LIFT].data) == "dlc"
    assert Endpoint(bench.contract.frame("HIL_DRIVE")).receive(m[DRIVE].data, True) == "id_type"
    bench.req(op="net_fault", frame="HIL_LIFT", kind="fd", count=1)
    got = lift(bench.step(10))
    assert got[0][1].is_fd and ep.receive(got[0][1].data, False, True) == "fd"
    bench.req(op="net_fault", frame="HIL_LIFT", kind="burst", value=4, count=1)
    got = lift(bench.step(10))
    assert len(got) == 4 and len({bytes(m.data) for _, m in got}) == 1
    assert bench.br.frames_out_by_id[LIFT] == 1 + 1 + 1 + 4     # cycles 0, 10, 20, 30 x 4


def test_bus_off_silences_every_frame_of_the_bench_and_says_it_is_simulated(bench):
    bench.step(10)
    r = bench.req(op="net_fault", kind="bus_off", seconds=0.05)
    got = bench.step(80)
    assert [k for k, _ in got if k < 60] == []
    assert {m.arbitration_id for k, m in got if k >= 60} >= {LIFT, DRIVE}
    ev = [e for e in bench.br.events if e["kind"] == "net_fault"][0]
    assert ev["simulated"] is True and ev["fault"] == "bus_off" and r.ack["ok"]


def test_net_clear_ends_a_fault_at_the_boundary(bench):
    bench.step(5)
    bench.req(op="net_fault", frame="HIL_LIFT", kind="drop")
    assert lift(bench.step(50)) == []
    r = bench.req(op="net_clear", frame="HIL_LIFT")
    ks = [k for k, _ in lift(bench.step(30))]
    assert ks == [60, 70, 80] and r.ack["ended"][0]["why"] == "cleared"
    assert bench.br.summary()["net_faults"] == []


@pytest.mark.parametrize("msg, error", [
    ({"kind": "drop", "frame": "NOPE"}, "net_fault: frame 'NOPE': not a frame the bench sends "
                                        "(its frames: HIL_LIFT, HIL_DRIVE)"),
    ({"kind": "melt", "frame": "HIL_LIFT"}, "net_fault: kind 'melt': unknown"),
    ({"kind": "drop", "frame": "HIL_LIFT", "count": 0},
     "net_fault: count: 0 frames out of bounds (>= 1, <= 1e+07 frames)"),
    ({"kind": "drop", "frame": "HIL_LIFT", "count": 2.5}, "net_fault: count: 2.5 is not a whole number"),
    ({"kind": "drop", "frame": "HIL_LIFT", "seconds": 20},
     "net_fault: seconds: 20 s out of bounds (> 0, <= 10 s; the run's duration)"),
    ({"kind": "drop", "frame": "HIL_LIFT", "seconds": -1}, "out of bounds"),
    ({"kind": "drop", "frame": "HIL_LIFT", "seconds": 1, "count": 3}, "give count or seconds, not both"),
    ({"kind": "delay", "frame": "HIL_LIFT"}, "net_fault: delay: missing 'value'"),
    ({"kind": "delay", "frame": "HIL_LIFT", "value": "11 s"},
     "net_fault: delay: 11 s out of bounds (> 0, <= 10 s; the stated maximum)"),
    ({"kind": "cycle", "frame": "HIL_LIFT", "value": "2.5 ms"}, "is not a whole number of bench periods"),
    ({"kind": "counter_jump", "frame": "HIL_LIFT", "value": 1}, "out of bounds (>= 2, <= 15"),
    ({"kind": "counter_jump", "frame": "HIL_DRIVE", "value": 300}, "<= 255"),
    ({"kind": "burst", "frame": "HIL_LIFT", "value": 1000}, "out of bounds (>= 2, <= 64 copies)"),
    ({"kind": "dlc", "frame": "HIL_LIFT", "value": 8}, "give another length than the frame's 8"),
    ({"kind": "dlc", "frame": "HIL_LIFT", "value": 12}, "give another length"),
    ({"kind": "drop", "frame": "HIL_LIFT", "value": 3}, "net_fault: drop: takes no value"),
    ({"kind": "bus_off", "frame": "HIL_LIFT"}, "give no frame"),
    ({"kind": "drop"}, "net_fault: drop: missing 'frame'"),
])
def test_bad_requests_are_refused_with_one_line_and_change_nothing(msg, error):
    b = Bench(duration_s=10.0)
    try:
        b.step(2)
        r = b.req(op="net_fault", **msg)
        got = b.step(20)
        assert not r.ack["ok"] and error in r.ack["error"], r.ack
        assert "\n" not in r.ack["error"]
        assert not b.br.netfaults.active and len(lift(got)) == 2
        assert not [e for e in b.br.events if e["kind"].startswith("net_fault")]
    finally:
        b.close()


def test_e2e_faults_are_refused_on_a_frame_without_e2e():
    """The tiny rig's sensor frames carry no CRC nor alive counter."""
    import bridge_tiny
    chan = f"nf-{uuid.uuid4().hex[:8]}"
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}))
    bus.open()
    try:
        br = Bridge(bridge_tiny.contract(), bridge_tiny.plant(),
                    RunSpec.from_section(bridge_tiny.BRIDGE, "tiny", mode="fast",
                                         realtime_setup=False), bus)
        ctl = Control(br.port, history_s=0)
        r = ctl.submit({"op": "net_fault", "frame": "T_Sens", "kind": "crc"})
        ok = ctl.submit({"op": "net_fault", "frame": "0x200", "kind": "stale", "count": 2})
        br.step_cycle(ctl)
        assert r.ack["error"] == ("net_fault: crc: frame T_Sens has no E2E protection (e2e: none "
                                  "in its contract): no CRC or alive counter to corrupt")
        assert ok.ack["ok"] and ok.ack["fault"]["frame"] == "T_Sens"
    finally:
        bus.close()


def test_check_request_is_the_one_check():
    """The scenario collection check and the control path call the same function."""
    from hil.runtime.netfaults import check_request
    b = Bench()
    try:
        with pytest.raises(HilError, match="out of bounds"):
            check_request(b.contract.sensors, 1e-3, "drop", "HIL_LIFT", count=10**9)
        f, value, count, n = check_request(b.contract.sensors, 1e-3, "delay", "HIL_LIFT",
                                           value="5 ms", seconds=0.25)
        assert f.name == "HIL_LIFT" and value == pytest.approx(0.005) and n == 250
    finally:
        b.close()


def test_hil_ctl_net_fault_restbus_and_stimulus_reach_the_bench(tmp_path, capsys):
    """``hil ctl`` over the control socket (its argument parsing into requests), the bench
    stepped meanwhile; a refused request is one line, exit 2 (HilError)."""
    b = Bench(duration_s=10.0)
    b.br.restbus = Restbus(b.br, b.contract.restbus)
    b.br.tunable = ("load.payload",)
    sock = tmp_path / "c.sock"
    srv = ControlServer(b.ctl, sock).start()
    try:
        def ctl(*argv):
            out = {}
            args = build_parser().parse_args(["ctl", "--socket", str(sock), *argv])
            th = threading.Thread(target=lambda: out.update(rc=_call(cmd_ctl, args)))
            th.start()
            while th.is_alive():
                b.step(1)
                th.join(0.001)
            return out["rc"]
        assert ctl("net-fault", "HIL_LIFT", "delay", "5ms", "--seconds", "0.1") == 0
        ack = json.loads(capsys.readouterr().out)
        assert ack["fault"]["fault"] == "delay" and ack["fault"]["value"] == pytest.approx(0.005)
        assert ack["fault"]["seconds"] == pytest.approx(0.1)
        assert ctl("net-fault", "-", "bus_off", "--seconds", "0.02") == 0
        assert json.loads(capsys.readouterr().out)["fault"]["fault"] == "bus_off"
        assert ctl("restbus", "DSP", "off") == 0
        assert json.loads(capsys.readouterr().out)["on"] is False and b.br.restbus.off == {"DSP"}
        assert ctl("stimulus", "param.load.payload", "steps", "values=100,200", "every=0.01") == 0
        assert json.loads(capsys.readouterr().out)["stimulus"]["hi"] == 200.0
        assert ctl("net-clear") == 0
        err = ctl("net-fault", "HIL_LIFT", "burst", "1000")
        assert err == "hil: ctl: net_fault: burst: 1000 copies out of bounds (>= 2, <= 64 copies)"
    finally:
        srv.close()
        b.close()


def _call(fn, args):
    try:
        return fn(args)
    except HilError as e:
        return f"hil: {e}"


def test_faulted_frames_go_through_the_transmit_thread_in_scaled_time():
    """Out of lockstep the cycle hands its frames to the transmit thread
    (hil.runtime.busio): a faulted frame keeps its length, id type and copies there."""
    prof = load_profile(str(NET))
    ch = profile_channels(prof)
    c = contract_for(prof, channels=ch, warn=None)
    chan = f"nft-{uuid.uuid4().hex[:8]}"
    bus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}))
    bus.open()
    rx = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    try:
        br = Bridge(c, prof.make_plant(), RunSpec.from_profile(prof, mode="scaled", scale=4.0,
                                                               realtime_setup=False), bus,
                    channels=ch)
        ctl = Control(br.port, history_s=0)
        for msg in ({"frame": "HIL_LIFT", "kind": "dlc", "value": 6, "count": 3},
                    {"frame": "HIL_DRIVE", "kind": "id_type", "count": 2},
                    {"frame": "HIL_DRIVE", "kind": "burst", "value": 3, "count": 1}):
            ctl.submit({"op": "net_fault", **msg})
        s = br.run(0.2, control=ctl)
        assert s["bus_io"]["mode"] == "thread"
        got = list(iter(lambda: rx.recv(0), None))
        lift = [m for m in got if m.arbitration_id == LIFT]
        drive = [m for m in got if m.arbitration_id == DRIVE]
        assert [len(m.data) for m in lift[:4]] == [6, 6, 6, 8] and len(lift) == 20
        # the first HIL_DRIVE: 29-bit, three copies (burst); the second 29-bit; then 11-bit
        assert [m.is_extended_id for m in drive[:5]] == [True, True, True, True, False]
        assert len(drive) == 22 and s["frames"]["out_by_id"]["0x3A1"] == 22
    finally:
        rx.shutdown()
        bus.close()


def test_on_a_can_fd_frame_the_lengths_are_fds_and_fd_off_is_refused_above_8_bytes():
    from hil.runtime.netfaults import check_request
    prof = load_profile("forklift_fd")
    c = contract_for(prof, channels=profile_channels(prof), warn=None)
    f, n, _c, _n = check_request(c.sensors, 1e-3, "dlc", "HIL_SENS_FD", 48, count=1)
    assert f.is_fd and n == 48
    with pytest.raises(HilError, match="give another length than the frame's 64 .CAN FD: 0, 1"):
        check_request(c.sensors, 1e-3, "dlc", "HIL_SENS_FD", 50)
    with pytest.raises(HilError, match="has 64 bytes, more than a classic frame holds"):
        check_request(c.sensors, 1e-3, "fd", "HIL_SENS_FD")
    with pytest.raises(HilError, match="HIL_SENS_FD has no E2E protection"):
        check_request(c.sensors, 1e-3, "crc", "HIL_SENS_FD")


def test_the_live_views_network_fault_buttons_are_requests_of_the_control_path(bench):
    """hil.live.params: ``net.FRAME.KIND`` booleans, on while the fault is active in the
    bench's state record, switched by net_fault / net_clear (the page draws a bool with a
    kind as a button in its frame's row)."""
    from hil.live.feed import bench_state
    from hil.live.params import describe, to_request, values_from_state
    d = describe(bench.channels, bench.br.port)
    p = d["parameters"]
    assert {n for n in p if n.startswith("net.HIL_LIFT.")} == {
        "net.HIL_LIFT.drop", "net.HIL_LIFT.crc", "net.HIL_LIFT.counter_freeze",
        "net.HIL_LIFT.stale", "net.HIL_LIFT.id_type", "net.HIL_LIFT.fd"}
    req = to_request(d, "net.HIL_LIFT.crc", True)
    assert req == {"op": "net_fault", "frame": "HIL_LIFT", "kind": "crc"}
    r = bench.req(**req)
    bench.step(1)
    assert r.ack["ok"]
    v = values_from_state(d, bench_state(bench.br.port.snapshot(), 0))
    assert v["net.HIL_LIFT.crc"] is True and v["net.HIL_LIFT.drop"] is False
    bench.req(**to_request(d, "net.HIL_LIFT.crc", False))
    bench.step(1)
    assert values_from_state(d, bench_state(bench.br.port.snapshot(), 0))["net.HIL_LIFT.crc"] is False
    with pytest.raises(ValueError, match="expected true or false"):
        to_request(d, "net.HIL_LIFT.crc", "on")

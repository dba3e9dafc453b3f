"""Each network fault against the reference controller (hil.ecu.controller): what it does
about it, and that a controller that ignores the fault fails the same check.

The bench and the controller run in one process, in lockstep (the bench held, advanced by
the test), on python-can's virtual bus, on tests/profiles/forklift_net.yaml (10 ms frames,
E2E-protected sensor frames). The controller's sensor-frame timeout is 50 of a frame's
cycles (bridge.watchdog_cycles): 0.5 s. Each fault starts at t = 1.0 s, in the lift.

"Ignores the fault" is the same controller with its frame timeout switched off
(``frame_timeout = False``, what ``hil controller --no-frame-timeout`` sets): the check that
passes on the controller fails on it (``assert_detects`` raises), shown per fault."""

from __future__ import annotations

import threading
import uuid
from pathlib import Path

import pytest

from hil.profiles import load_profile
from hil.contract.dbc import contract_for, profile_channels
from hil.ecu.controller import Controller, make_cycle
from hil.runtime.bridge import Bridge
from hil.runtime.bus import BusConfig, ManagedBus
from hil.runtime.control import Control
from hil.runtime.spec import RunSpec

NET = Path(__file__).resolve().parent / "profiles" / "forklift_net.yaml"
T_FAULT = 1.0


def run_pair(fault: dict | None, duration: float = 2.2, frame_timeout: bool = True,
             after=None) -> tuple[dict, Bridge, Controller]:
    """Bench and controller for ``duration`` simulated seconds, ``fault`` (a net_fault
    request) applied at T_FAULT; the controller's summary, the bridge, the controller."""
    prof = load_profile(str(NET))
    chan = f"nfe-{uuid.uuid4().hex[:8]}"
    bch = profile_channels(prof)
    contract = contract_for(prof, channels=bch, warn=None)
    bbus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}))
    cbus = ManagedBus(BusConfig("virtual", chan, {"receive_own_messages": False}))
    bbus.open()
    cbus.open()
    br = Bridge(contract, prof.make_plant(),
                RunSpec.from_profile(prof, mode="fast", realtime_setup=False), bbus, channels=bch)
    ctl = Control(br.port, history_s=duration + 1, hold=True, run_s=duration)
    cch = profile_channels(prof)
    ecu_contract = contract_for(prof, channels=cch, warn=None)
    ecu = Controller(ecu_contract, cch, make_cycle(prof, None, period=0.01), cbus, 1e-3)
    ecu.frame_timeout = frame_timeout
    out = {}
    te = threading.Thread(target=lambda: out.setdefault("ecu", ecu.run(
        duration_s=duration, wait_first_s=20.0)), daemon=True)
    tb = threading.Thread(target=lambda: out.setdefault("bench", br.run(duration, control=ctl)), daemon=True)
    te.start()
    tb.start()
    try:
        k_fault = int(round(T_FAULT / br.period_s))
        assert ctl.request({"op": "advance", "until_k": k_fault}, timeout=120)["ok"]
        if fault is not None:
            ack = ctl.request({"op": "net_fault", **fault}, timeout=30)
            assert ack["ok"], ack
        if after is not None:
            after(ctl, br)
        ctl.request({"op": "advance", "until_k": int(round(duration / br.period_s))}, timeout=120)
        ctl.request({"op": "stop"}, timeout=30)
        tb.join(60)
        ecu.stop_requested = True
        te.join(60)
    finally:
        ecu.stop_requested = True
        br.stop_requested = True
        bbus.close()
        cbus.close()
    return out.get("ecu") or ecu.summary(), br, ecu


def assert_detects(s: dict, frame: str, by: float) -> None:
    """The controller latched the frame's timeout, after the fault began and by ``by`` s
    after it, and stopped the machine (its last commands 0)."""
    f = s["fault"]
    assert f is not None, f"the controller did not notice the fault (fault: None)"
    assert f["code"] == "timeout" and f["frame"] == frame, f
    t = f["t"]
    assert T_FAULT < t <= T_FAULT + by, f
    rows = s["record"]["rows"]
    cols = s["record"]["columns"]
    last = rows[-1]
    assert all(last[cols.index(n)] == 0.0 for n in ("speed_ref", "valve_open")), last


@pytest.fixture(scope="module")
def healthy():
    s, br, _ = run_pair(None)
    return s, br


def test_without_a_fault_the_controller_lifts_and_latches_nothing(healthy):
    s, br = healthy
    assert s["fault"] is None and s["rejected"] == {}
    cols = s["record"]["columns"]
    assert max(r[cols.index("speed_ref")] for r in s["record"]["rows"]) > 10.0
    assert [e["kind"] for e in br.events if e["kind"] == "watchdog"] == []


# (the fault, the frame whose timeout the controller must latch, by how long after it)
DETECTED = {
    "drop": ({"frame": "HIL_DRIVE", "kind": "drop", "seconds": 1.0}, "HIL_DRIVE", 0.62),
    "drop_tick": ({"frame": "HIL_LIFT", "kind": "drop", "seconds": 0.8}, "HIL_LIFT", 0.82),
    "crc": ({"frame": "HIL_DRIVE", "kind": "crc", "seconds": 1.0}, "HIL_DRIVE", 0.62),
    "counter_freeze": ({"frame": "HIL_DRIVE", "kind": "counter_freeze", "seconds": 1.0},
                       "HIL_DRIVE", 0.62),
    "dlc": ({"frame": "HIL_DRIVE", "kind": "dlc", "value": 7, "seconds": 1.0}, "HIL_DRIVE", 0.62),
    "id_type": ({"frame": "HIL_DRIVE", "kind": "id_type", "seconds": 1.0}, "HIL_DRIVE", 0.62),
    "fd": ({"frame": "HIL_DRIVE", "kind": "fd", "seconds": 1.0}, "HIL_DRIVE", 0.62),
    "cycle": ({"frame": "HIL_DRIVE", "kind": "cycle", "value": 0.6, "seconds": 1.0},
              "HIL_DRIVE", 0.62),
    "delay": ({"frame": "HIL_DRIVE", "kind": "delay", "value": 0.6, "seconds": 1.0},
              "HIL_DRIVE", 0.62),
    "bus_off": ({"kind": "bus_off", "seconds": 0.8}, "HIL_LIFT", 0.82),
}


@pytest.mark.parametrize("case", list(DETECTED))
def test_the_controller_latches_the_frames_timeout_and_one_that_ignores_it_fails(case):
    fault, frame, by = DETECTED[case]
    s, br, _ = run_pair(fault)
    assert_detects(s, frame, by)
    assert [e["kind"] for e in br.events if e["kind"].startswith("net_fault")][:1] == ["net_fault"]
    # the same controller with its check off: the same assertion goes red
    s_off, _, _ = run_pair(fault, frame_timeout=False)
    with pytest.raises(AssertionError, match="did not notice"):
        assert_detects(s_off, frame, by)


RIDDEN = {
    # (the fault, the rejections the controller counts for it, at least)
    "drop_3": ({"frame": "HIL_DRIVE", "kind": "drop", "count": 3}, {"counter_jump": 1}),
    "counter_jump": ({"frame": "HIL_LIFT", "kind": "counter_jump", "value": 4},
                     {"counter_jump": 1}),
    "burst": ({"frame": "HIL_DRIVE", "kind": "burst", "value": 3, "seconds": 0.5},
              {"counter_stale": 100}),
    "jitter": ({"frame": "HIL_DRIVE", "kind": "jitter", "value": 0.008, "seconds": 0.5}, {}),
    "crc_once": ({"frame": "HIL_DRIVE", "kind": "crc", "count": 2}, {"crc": 2}),
}


@pytest.mark.parametrize("case", list(RIDDEN))
def test_a_fault_within_the_timeout_is_ridden_through(case):
    """A few lost or refused frames, copies, a late frame: within the timeout, no stop
    (a controller that stopped on every lost frame would fail here), the frames the
    checks refuse counted."""
    fault, rejected = RIDDEN[case]
    s, br, ecu = run_pair(fault)
    assert s["fault"] is None
    for why, n in rejected.items():
        assert s["rejected"].get(why, 0) >= n, s["rejected"]
    assert set(s["rejected"]) <= set(rejected) | {"counter_jump"}, s["rejected"]


def test_stale_data_with_a_good_counter_is_a_miss_of_the_reference_controller():
    """Frozen position values under a running counter and a right CRC pass every check
    of the controller: it lifts on, blind (docs/network.md names the miss). The test says
    what happens; it fails once the controller learns to see it (then move the case to
    DETECTED)."""
    s, br, ecu = run_pair({"frame": "HIL_LIFT", "kind": "stale", "seconds": 1.0})
    assert s["fault"] is None and s["rejected"] == {}
    cols = s["record"]["columns"]
    rows = s["record"]["rows"]
    k0 = int(T_FAULT / 1e-3)
    seen = [r[cols.index("position")] for r in rows if k0 + 20 <= r[0] < k0 + 900]
    assert len(set(seen)) == 1                      # the controller saw the fork stand still
    true_x = ctl_history(br, "x_fork", k0 + 20, k0 + 900)
    assert max(true_x) - min(true_x) > 0.02         # while it moved (over 20 mm)


def ctl_history(br, name, k_from, k_to):
    ctl = br.control
    h = ctl.hist
    col = ctl.columns()[name]
    return [float(h[k % len(h), col]) for k in range(k_from, k_to)]

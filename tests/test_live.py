"""The live view (hil.live) with a client nobody here wrote: the ``websockets`` library
speaking Foxglove's WebSocket protocol (the SDK names it ``foxglove.sdk.v1``, the same
protocol as ``foxglove.websocket.v1``) to a real ``hil run --live``: advertise, subscribe,
receive decoded messages; a client that stops reading costs neither the bench nor memory.
The layout file and the parameter names are checked against the bench they describe."""

from __future__ import annotations

import asyncio
import json
import re
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
import websockets

from hil.profiles import load_profile
from hil.io.mcap_read import read_mcap
from hil.contract.dbc import contract_for, profile_channels
from hil.live import layout as live_layout
from hil.live.feed import DEFAULT_PORT, LIVE_PENDING_BYTES, parse_live
from hil.live.params import describe, to_request, values_from_state

ROOT = Path(__file__).resolve().parents[1]
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


# ---------------------------------------------------------------- pieces
def test_parse_live_forms_and_errors():
    assert parse_live(None) == ("127.0.0.1", DEFAULT_PORT)
    assert parse_live("") == ("127.0.0.1", DEFAULT_PORT)
    assert parse_live("9000") == ("127.0.0.1", 9000)
    assert parse_live("0.0.0.0:9001") == ("0.0.0.0", 9001)
    assert parse_live("[::1]:0") == ("::1", 0)
    assert parse_live("bench-pc") == ("bench-pc", DEFAULT_PORT)
    for bad in ("host:port", "h:70000", ":-1"):
        with pytest.raises(ValueError):
            parse_live(bad)


def test_bad_live_address_is_one_line_exit_2(tmp_path):
    p = subprocess.run([sys.executable, "-m", "hil.cli", "run", "--profile", "forklift", "--bus",
                        "virtual", "--channel", "live-bad", "--duration", "0.1", "--no-rt",
                        "--live", "127.0.0.1:99999"], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines()[-1].startswith("hil: --live: '127.0.0.1:99999': expected HOST:PORT")
    # a port another program holds: one line, exit 2, the run does not start
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = subprocess.run([sys.executable, "-m", "hil.cli", "run", "--profile", "forklift", "--bus",
                            "virtual", "--channel", "live-busy", "--duration", "0.1", "--no-rt",
                            "--live", f"127.0.0.1:{port}"], cwd=ROOT, capture_output=True,
                           text=True, timeout=300)
    assert p.returncode == 2
    last = p.stderr.strip().splitlines()[-1]
    assert last.startswith(f"hil: --live: 127.0.0.1:{port}: ") and "in use" in last, last


def test_fault_parameters_round_trip_through_requests_and_state():
    prof = load_profile("forklift")
    chans = profile_channels(prof)
    d = describe(chans)
    p = d["parameters"]
    assert p["fault.p_cyl.open_wire"]["value"] is False
    assert p["fault.p_cyl.offset"]["value"] == "off" and p["fault.p_cyl.offset"]["unit"] == "Pa"
    # as requests of the control path (hil.runtime.control)
    assert to_request(d, "fault.p_cyl.open_wire", True) == \
        {"op": "fault", "channel": "p_cyl", "kind": "open_wire", "value": None}
    assert to_request(d, "fault.p_cyl.open_wire", False) == \
        {"op": "clear", "channel": "p_cyl", "kind": "open_wire"}
    assert to_request(d, "fault.p_cyl.offset", "5 bar") == \
        {"op": "fault", "channel": "p_cyl", "kind": "offset", "value": "5bar"}
    assert to_request(d, "fault.p_cyl.offset", "off")["op"] == "clear"
    with pytest.raises(ValueError):
        to_request(d, "fault.p_cyl.open_wire", "yes")
    with pytest.raises(ValueError):
        to_request(d, "fault.nope.open_wire", True)
    assert not any(n.startswith("param.") for n in p)     # without a bridge: faults only
    # what a /bench/state record with an active offset of 5 bar on p_cyl shows
    v = values_from_state(d, {"faults": {"p_cyl": {"offset": 5e5, "open_wire": None}}})
    assert v["fault.p_cyl.offset"] == "500000 Pa" and v["fault.p_cyl.open_wire"] is True
    assert v["fault.p_pump.open_wire"] is False and v["fault.p_pump.offset"] == "off"


def test_layout_file_is_current_and_names_what_the_forklift_serves():
    text = live_layout.LAYOUT_FILE.read_text()
    assert text == live_layout.layout_json(), "run python -m hil.live.layout"
    lay = json.loads(text)
    prof = load_profile("forklift")
    contract = contract_for(prof, channels=profile_channels(prof))
    cmd_signals = {s.name for f in contract.commands for s in f.signals}
    paths = [s["value"] for cfg in lay["configById"].values() for s in cfg.get("paths", [])]
    assert paths, "no plotted paths"
    for path in paths:
        topic, _, field = path.partition(".")
        if topic == "/plant/state":
            group, _, name = field.partition(".")
            assert name in (prof.model.channels if group == "channels" else prof.model.inputs), path
        elif topic == "/can/signals/FL_Cmd":
            assert field in cmd_signals, path
        elif topic == "/bench/state":
            assert field == "state"
        else:
            raise AssertionError(f"{path}: a topic the live view does not serve")
    for want in ("p_pump", "p_cyl", "x_fork", "speed_ref", "valve_open"):
        assert any(p.endswith("." + want) for p in paths), want
    kinds = {k.split("!")[0] for k in lay["configById"]}
    assert {"Plot", "StateTransitions", "RawMessages", "RosOut", "Parameters"} <= kinds

    def leaves(n):
        return [n] if isinstance(n, str) else leaves(n["first"]) + leaves(n["second"])
    assert sorted(leaves(lay["layout"])) == sorted(lay["configById"])


# ---------------------------------------------------------------- a real run
def start_run(tmp_path, duration: float, *extra) -> tuple[subprocess.Popen, str]:
    """``hil run --live 127.0.0.1:0`` on a virtual bus (no ECU: the bench stays in its safe
    state and sends its sensor frames), a fault inserted at start (an event); the WebSocket
    URL from its stderr."""
    cmd = [sys.executable, "-m", "hil.cli", "run", "--profile", "forklift", "--bus", "virtual",
           "--channel", f"live-{tmp_path.name}", "--duration", str(duration), "--no-rt",
           "--log", str(tmp_path / "run.mcap"), "--summary", str(tmp_path / "run.json"),
           "--live", "127.0.0.1:0", "--fault", "p_pump:offset=1bar", *extra]
    p = subprocess.Popen(cmd, cwd=ROOT, stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 180
    for line in p.stderr:
        m = re.search(r"Foxglove at (ws://\S+),", line)
        if m:
            return p, m.group(1)
        if time.monotonic() > end:
            break
    p.kill()
    raise AssertionError(f"hil run --live did not say where it listens: {p.stderr.read()}")


def finish(p: subprocess.Popen, tmp_path) -> dict:
    rest = p.stderr.read()
    assert p.wait(timeout=120) == 0, rest
    return json.loads((tmp_path / "run.json").read_text())


async def handshake(url: str, **kw):
    ws = await websockets.connect(url, subprotocols=SUBPROTOCOLS, **kw)
    assert ws.subprotocol in SUBPROTOCOLS
    info = json.loads(await ws.recv())
    assert info["op"] == "serverInfo" and "parameters" in info["capabilities"]
    return ws


async def subscribe_all(ws, timeout: float = 10.0) -> dict[int, dict]:
    """Wait for the advertisements of the run's topics and subscribe to every one."""
    chans: dict[int, dict] = {}
    need = {"/plant/state", "/can/tx", "/bench/state", "/log", "/events"}
    end = time.monotonic() + timeout
    while not need <= {c["topic"] for c in chans.values()} and time.monotonic() < end:
        try:
            m = await asyncio.wait_for(ws.recv(), 1.0)
        except asyncio.TimeoutError:
            continue
        if isinstance(m, str) and json.loads(m)["op"] == "advertise":
            for c in json.loads(m)["channels"]:
                chans[c["id"]] = c
    assert need <= {c["topic"] for c in chans.values()}, sorted(c["topic"] for c in chans.values())
    subs = {i + 1: c for i, c in enumerate(chans.values())}
    await ws.send(json.dumps({"op": "subscribe",
                              "subscriptions": [{"id": i, "channelId": c["id"]} for i, c in subs.items()]}))
    return subs


def test_websockets_client_subscribes_and_receives_decoded_messages(tmp_path):
    p, url = start_run(tmp_path, 8.0)

    async def client():
        ws = await handshake(url)
        subs = await subscribe_all(ws)
        got: dict[str, list] = {}
        t_end = time.monotonic() + 2.5
        while time.monotonic() < t_end:
            m = await asyncio.wait_for(ws.recv(), 5.0)
            if isinstance(m, bytes):
                op, sid, log_time = struct.unpack_from("<BIQ", m)
                assert op == 1
                got.setdefault(subs[sid]["topic"], []).append((log_time, m[13:]))
        await ws.close()
        return subs, got
    subs, got = asyncio.run(client())
    summary = finish(p, tmp_path)
    by_topic = {c["topic"]: c for c in subs.values()}
    # the log's own JSON schemas, and foxglove.Log for the events
    assert by_topic["/can/tx"]["schemaName"] == "hil.CanFrame"
    assert by_topic["/can/tx"]["encoding"] == "json"
    assert by_topic["/log"]["schemaName"] == "foxglove.Log"
    # the plant state at the profile's state rate (1 kHz; a client that cannot keep up with
    # every topic loses its oldest messages, so fewer arrive on a loaded machine): in order,
    # on the 1 ms grid, each a decoded record with every channel of the rig
    states = [json.loads(b) for _t, b in got["/plant/state"]]
    assert len(states) > 100
    ts = [s["t"] for s in states]
    assert ts == sorted(ts) and ts[-1] - ts[0] > 0.2
    assert all(abs(t * 1e3 - round(t * 1e3)) < 1e-6 for t in ts)
    assert set(states[0]["channels"]) == set(load_profile("forklift").model.channels)
    # log times are wall clock (the run's start plus the loop clock): within the test's span
    lt = [t for t, _b in got["/plant/state"]]
    assert abs(lt[-1] / 1e9 - time.time()) < 60
    assert abs((lt[-1] - lt[0]) / 1e9 - (ts[-1] - ts[0])) < 1e-6
    # sensor frames as the log has them; the bench without an ECU: safe state, counters up
    frames = [json.loads(b) for _t, b in got["/can/tx"]]
    assert {f["dir"] for f in frames} == {"tx"} and {f["id"] for f in frames} == {0x200, 0x201}
    bench = [json.loads(b) for _t, b in got["/bench/state"]]
    assert bench and bench[-1]["state"] == "safe" and bench[-1]["frames_out"] > bench[0]["frames_out"]
    # the bench's own record agrees: what was served was logged, none dropped on the way
    live = summary["live"]
    assert live["dropped"] == 0 and live["written"] >= len(states) + len(frames)
    assert summary["log"]["dropped"] == 0


def test_client_that_stops_reading_costs_neither_the_loop_nor_memory(tmp_path):
    """A client subscribes to everything and then reads nothing for 8 s: the server keeps
    taking the bench's records (what it costs the loop's timing is the benchmark's,
    bench/bench_live.py: this machine is shared, a test cannot judge a p99) (the SDK drops that client's oldest messages beyond its
    backlog), its memory stays flat, and the bench's side never backs up: nothing dropped
    on the way, its buffer far below its bound."""
    p, url = start_run(tmp_path, 12.0)

    async def client():
        # max_queue=1 and a small read buffer: the library stops reading from the socket
        # as soon as one message waits, so the kernel's buffers fill and the server sees a
        # client that does not read
        ws = await handshake(url, max_queue=1, max_size=1 << 20)
        await subscribe_all(ws)
        pid = server_pid(p.pid)
        rss = []
        for _ in range(8):
            await asyncio.sleep(1.0)          # not reading
            rss.append(rss_kib(pid))
        # reading again: the connection is alive, newest data arrives
        got = 0
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            try:
                m = await asyncio.wait_for(ws.recv(), 1.0)
            except asyncio.TimeoutError:
                break
            got += isinstance(m, bytes)
        await ws.close()
        return rss, got
    rss, got = asyncio.run(client())
    summary = finish(p, tmp_path)
    live = summary["live"]
    assert got > 0
    # memory flat while not read: the SDK's per-client backlog is bounded (1024 messages);
    # the growth between the 2nd and the 8th second is a few MiB at most
    assert rss[-1] - rss[1] < 8 * 1024, rss
    # the bench's side: nothing dropped, the buffer towards the server never near its bound
    assert live["dropped"] == 0 and live["pending_max_bytes"] < LIVE_PENDING_BYTES / 4, live
    # the server took everything the bench logged (written counts what reached a subscriber)
    assert live["logged"] > 12 * 1000


def server_pid(bridge_pid: int) -> int:
    """The live server: the bridge's child running hil.live.server."""
    for task in Path(f"/proc/{bridge_pid}/task").iterdir():
        for child in (task / "children").read_text().split():
            if "hil.live.server" in Path(f"/proc/{child}/cmdline").read_text():
                return int(child)
    raise AssertionError("no live server process under the bridge")


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")



def test_set_parameters_over_the_connection_and_see_the_effect_in_the_mcap(tmp_path):
    """Foxglove parameters: read the faults and the tunable parameters, open p_cyl's wire
    and set the forklift's payload; each comes back as the bench's value (read from
    /bench/state), is applied at a cycle boundary by the control path and logged as an
    event; in the MCAP the p_cyl sensor frames read the open wire's voltage from that
    cycle on."""
    prof = load_profile("forklift")
    chan = profile_channels(prof)["p_cyl"]
    p, url = start_run(tmp_path, 7.0)

    async def client():
        ws = await handshake(url)
        # the loop runs once its first frames are advertised; the second before the fault
        # is counted from there (the server listens before the loop starts, on a busy
        # machine a second or more before)
        end = time.monotonic() + 30
        while time.monotonic() < end:
            m = await asyncio.wait_for(ws.recv(), 30)
            if isinstance(m, str) and json.loads(m)["op"] == "advertise" and any(
                    c["topic"] == "/can/tx" for c in json.loads(m)["channels"]):
                break
        await ws.send(json.dumps({"op": "getParameters", "parameterNames": [], "id": "all"}))
        await ws.send(json.dumps({"op": "subscribeParameterUpdates",
                                  "parameterNames": ["fault.p_cyl.open_wire", "param.load.payload"]}))
        first = None
        updates: dict = {}
        stage = 0
        end = time.monotonic() + 20
        while time.monotonic() < end and stage < 3:
            try:
                m = await asyncio.wait_for(ws.recv(), 1.0)
            except asyncio.TimeoutError:
                continue
            if not isinstance(m, str):
                continue
            o = json.loads(m)
            if o["op"] != "parameterValues":
                continue
            vals = {q["name"]: q.get("value") for q in o["parameters"]}
            if o.get("id") == "all" and stage == 0:
                first = vals
                await asyncio.sleep(1.0)          # a second of the bench before the change
                await ws.send(json.dumps({"op": "setParameters", "id": "fault", "parameters": [
                    {"name": "fault.p_cyl.open_wire", "value": True}]}))
                stage = 1
                continue
            if o.get("id") is None:               # the bench's values, published on change
                updates.update(vals)
            if stage == 1 and updates.get("fault.p_cyl.open_wire") is True:
                # the payload later, so that it does not move p_cyl in the window after the fault
                await asyncio.sleep(0.8)
                await ws.send(json.dumps({"op": "setParameters", "id": "payload", "parameters": [
                    {"name": "param.load.payload", "value": 250.0}]}))
                stage = 2
            elif stage == 2 and updates.get("param.load.payload") == 250.0:
                stage = 3
        await ws.close()
        return first, updates
    first, updates = asyncio.run(client())
    finish(p, tmp_path)
    assert first["fault.p_cyl.offset"] == "off" and first["fault.p_cyl.open_wire"] is False
    assert isinstance(first["param.load.payload"], float) and first["param.load.payload"] != 250.0
    assert updates.get("fault.p_cyl.open_wire") is True, updates
    assert updates.get("param.load.payload") == 250.0, updates
    log = read_mcap(tmp_path / "run.mcap", topics=["/events", "/can/signals/FL_Sensors"])
    ctl = [e for _t, e in log.messages["/events"] if e["kind"] == "control"]
    fault = next(e for e in ctl if e["op"] == "fault")
    assert fault["channel"] == "p_cyl" and fault["fault"] == "open_wire" and not fault["removed"]
    assert any(e["op"] == "set" and e["name"] == "load.payload" and e["value"] == 250.0 for e in ctl)
    # the effect: the p_cyl counts the ECU receives, 0.5 s before against 0.5 s after the
    # cycle the fault applied at (the fork rests, no ECU: p_cyl reads about 0 V, mid-scale of
    # the +-10 V ADC); with the wire open the input reads the channel's open-wire voltage
    k = round(fault["t"] / 1e-3)             # the cycle it applied at (t = k * period)
    # a sensor frame of cycle kk is logged at its send time, (kk + 1) periods
    frames = [(round(t * 1e-6) - 1, sig["p_cyl"]) for t, sig in log.messages["/can/signals/FL_Sensors"]]
    before = [c for kk, c in frames if k - 500 <= kk < k]
    after = [c for kk, c in frames if k + 2 <= kk < k + 500]
    assert len(before) > 100 and len(after) > 100
    d = chan.describe()
    mid = 2 ** (d["adc_bits"] - 1)            # 0 V on the bipolar ADC
    wire = mid + d["open_wire_volts"] / d["volts_per_count"]
    assert abs(sum(before) / len(before) - mid) < 20, sum(before) / len(before)
    assert abs(sum(after) / len(after) - wire) < 5, (sum(after) / len(after), wire)
    # the first frames after k already read it: applied at that cycle boundary
    first = [c for kk, c in frames if k <= kk < k + 2]
    assert first and all(abs(c - wire) < 10 for c in first), (first, wire)


def test_a_target_of_the_reference_controller_set_over_the_connection(tmp_path):
    """The reference controller's targets are Foxglove parameters too (``ecu.NAME``, listed
    once it has said hello on the bench's ECU link): a client sets ``ecu.bottom_height``
    while the lockstep bench is held at 1 s (mid-lift); the change goes through the bench's
    control path (event ``control`` at that cycle), the controller applies it at that tick
    (event ``ecu_param``), the client sees the bench's value, and the fork comes down to
    the new bottom instead of the profile's."""
    from hil.procs import free_udp_port
    from hil.runtime.control import ControlClient
    bus = ["--bus", "udp_multicast", "--bus-opt", f"port={free_udp_port()}"]
    sock, link, events = tmp_path / "ctl.sock", tmp_path / "ecu.sock", tmp_path / "events.jsonl"
    run = subprocess.Popen(
        [sys.executable, "-m", "hil.cli", "run", "--profile", "forklift", *bus, "--fast",
         "--no-rt", "--control", str(sock), "--hold", "--ecu-link", str(link),
         "--events-file", str(events), "--log", str(tmp_path / "run.mcap"),
         "--summary", str(tmp_path / "run.json"), "--live", "127.0.0.1:0"],
        cwd=ROOT, stderr=subprocess.PIPE, text=True)
    ecu = subprocess.Popen(
        [sys.executable, "-m", "hil.cli", "controller", "--profile", "forklift", *bus,
         "--no-rt", "--linger", "1e6", "--wait", "600", "--ecu-link", str(link),
         "--target", "0.5", "--hold", "1.0"], cwd=ROOT, stderr=subprocess.DEVNULL)
    try:
        url = None
        for line in run.stderr:
            m = re.search(r"Foxglove at (ws://\S+),", line)
            if m:
                url = m.group(1)
                break
        assert url, "hil run --live did not say where it listens"
        end = time.monotonic() + 180
        while not sock.exists() and time.monotonic() < end:
            time.sleep(0.05)
        with ControlClient(sock, timeout=None) as c:
            while not (c.call("read", names=["k"]).get("ecu") or {}).get("connected"):
                assert ecu.poll() is None and time.monotonic() < end, "no hello on the ECU link"
                time.sleep(0.05)
            c.call("advance", until_k=1000)        # held at 1 s: lifting

            async def client():
                ws = await handshake(url)
                await ws.send(json.dumps({"op": "subscribeParameterUpdates",
                                          "parameterNames": ["ecu.bottom_height"]}))
                first = {}
                while "ecu.bottom_height" not in first:     # listed once the state shows it
                    await ws.send(json.dumps({"op": "getParameters", "parameterNames": [],
                                              "id": "all"}))
                    m = json.loads(await asyncio.wait_for(ws.recv(), 30))
                    if m.get("op") == "parameterValues" and m.get("id") == "all":
                        first = {q["name"]: q.get("value") for q in m["parameters"]}
                    await asyncio.sleep(0.1)
                await ws.send(json.dumps({"op": "setParameters", "id": "bottom", "parameters": [
                    {"name": "ecu.bottom_height", "value": 0.2}]}))
                # applied while held (the control path serves requests between cycles)
                t_end = time.monotonic() + 60
                while not any(json.loads(x).get("name") == "ecu.bottom_height"
                              for x in (events.read_text().splitlines() if events.exists() else [])):
                    assert time.monotonic() < t_end, "the change never reached the bench"
                    await asyncio.sleep(0.05)
                # run on; the bench's value comes back once the controller has applied it
                await asyncio.get_running_loop().run_in_executor(
                    None, lambda: c.call("advance", until_k=7000))
                seen = None
                while seen != 0.2:
                    m = await asyncio.wait_for(ws.recv(), 30)
                    if isinstance(m, str) and json.loads(m)["op"] == "parameterValues":
                        vals = {q["name"]: q.get("value") for q in json.loads(m)["parameters"]}
                        seen = vals.get("ecu.bottom_height", seen)
                await ws.close()
                return first
            first = asyncio.run(client())
            c.call("stop")
        assert first["ecu.bottom_height"] == pytest.approx(0.02)     # the profile's
        assert isinstance(first["ecu.target_height"], float) and first["ecu.target_height"] == 0.5
        assert run.wait(timeout=120) == 0
    finally:
        for p in (run, ecu):
            if p.poll() is None:
                p.kill()
            p.wait()
    log = read_mcap(tmp_path / "run.mcap", topics=["/events", "/plant/state"])
    evs = [e for _t, e in log.messages["/events"]]
    (ctl,) = [e for e in evs if e["kind"] == "control" and e.get("name") == "ecu.bottom_height"]
    (app,) = [e for e in evs if e["kind"] == "ecu_param"]
    assert ctl["value"] == 0.2 and ctl["old"] == pytest.approx(0.02) and ctl["ecu"] is True
    # applied between cycles while held at cycle 1000, by the controller at that tick
    assert round(ctl["t"] / 1e-3) == 1000 and round(app["t"] / 1e-3) == 1000
    assert app["name"] == "bottom_height" and app["value"] == 0.2
    # the effect: after the lowering the fork rests at the new bottom (within the
    # controller's 5 mm stop band and its settle), far above the profile's 0.02 m
    x = [s["channels"]["x_fork"] for _t, s in log.messages["/plant/state"]]
    assert max(x) > 0.45 and abs(x[-1] - 0.2) < 0.010, (max(x), x[-1])

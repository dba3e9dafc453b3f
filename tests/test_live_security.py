"""Who may watch and who may steer the live view (hil.live.guard, docs/live.md "Security"),
and the bounds of every write (hil.runtime.control.check_bounds): a real ``hil run --live``
spoken to with the ``websockets`` library (not the project's own client) and plain HTTP.

- a foreign Origin (a page of another site in the user's browser) and a foreign Host (DNS
  rebinding) get 403 on both servers, are booked as events and change nothing;
- a client without the run's token is not offered the parameters capability and its
  write is refused (by the SDK, with a reason); a wrong token is no token;
- bound to 0.0.0.0 without ``--live-write`` the token steers nothing; with it, it does;
- set, force and pause-link are bounded (the parameter's declared bounds, the input's DBC
  range, the run's duration) through the control socket and through the live view alike;
- the control socket is the owner's only (mode 0600) in a folder nobody else can write.

The loopback run is started once for the module, the two bound to 0.0.0.0 once each: three
starts of ``hil run`` (a few seconds each, the compiled plant cached) and the waits for
answers that must not come make the file take about a minute."""

from __future__ import annotations

import asyncio
import http.client
import json
import os
import re
import socket
import stat
import subprocess
import sys
import threading
import time
import urllib.parse
import uuid
from pathlib import Path

import pytest
import websockets
from websockets.exceptions import InvalidStatus

from hil.errors import HilError
from hil.live.guard import FOXGLOVE_APP, Policy, check_origin_text
from hil.runtime.control import Control, ControlClient, ControlServer, check_bounds

ROOT = Path(__file__).resolve().parents[1]
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
EVIL = "http://evil.example"


# ---------------------------------------------------------------- the rules alone
def test_policy_hosts_origins_and_token():
    p = Policy("127.0.0.1", "s3cret", allow_origins=["https://lichtblick.example:8080/"])
    p.ws_port, p.http_port = 8765, 8766
    hdr = lambda host, origin=None: {"host": [host], **({"origin": [origin]} if origin else {})}
    assert p.refusal(hdr("127.0.0.1:8765"), 8765) is None
    assert p.refusal(hdr("localhost:8765"), 8765) is None
    assert p.refusal(hdr("[::1]:8765"), 8765) is None
    assert "foreign Host" in p.refusal(hdr("evil.example:8765"), 8765)      # DNS rebinding
    assert "foreign Host" in p.refusal(hdr("127.0.0.1:9999"), 8765)          # another port
    assert "foreign Host" in p.refusal(hdr("127.0.0.1"), 8765)               # no port
    assert "Host header" in p.refusal({}, 8765)
    assert "Host header" in p.refusal({"host": ["127.0.0.1:8765", "evil.example"]}, 8765)
    # Origins: none (apps, scripts), the page's own, Foxglove's web app, those allowed
    for ok in ("http://127.0.0.1:8766", "http://localhost:8766", FOXGLOVE_APP,
               "https://lichtblick.example:8080"):
        assert p.refusal(hdr("127.0.0.1:8765", ok), 8765) is None, ok
    for bad in (EVIL, "null", "http://127.0.0.1:8765", "https://127.0.0.1:8766",
                "http://evil.example:8766", "https://app.foxglove.dev.evil.example"):
        assert "foreign Origin" in p.refusal(hdr("127.0.0.1:8765", bad), 8765), bad
    assert p.steering and p.token_ok("s3cret")
    assert not p.token_ok("s3cre") and not p.token_ok("") and not p.token_ok(None)
    # beyond loopback: no steering without --live-write, whatever the token
    assert not Policy("0.0.0.0", "s3cret").token_ok("s3cret")
    assert Policy("0.0.0.0", "s3cret", write=True).token_ok("s3cret")
    w = Policy("0.0.0.0", "t")
    w.ws_port, w.http_port = 8765, 8766
    assert w.refusal(hdr("192.168.1.20:8765", "http://192.168.1.20:8766"), 8765) is None
    assert "foreign Host" in w.refusal(hdr("rebind.evil.example:8765"), 8765)
    with pytest.raises(ValueError):
        check_origin_text("app.foxglove.dev")
    with pytest.raises(ValueError):
        check_origin_text("https://app.foxglove.dev/path")


def test_check_bounds_names_the_bounds_in_one_line():
    check_bounds("set: x", 5.0, "kg", 0.0, 10.0)
    with pytest.raises(HilError, match=r"^set: x: 99999 kg out of bounds \(>= 0, <= 10000 kg\)$"):
        check_bounds("set: x", 99999.0, "kg", 0.0, 10000.0)
    with pytest.raises(HilError, match=r"out of bounds \(> 0 Pa\)"):
        check_bounds("set: p", 0.0, "Pa", positive=True)
    with pytest.raises(HilError, match="out of bounds"):
        check_bounds("force: u", float("inf"), "-")


def test_live_options_without_live_and_a_bad_origin_are_one_line_exit_2():
    p = hil("run", "--profile", "forklift", "--bus", "virtual", "--duration", "0.1", "--live-write")
    assert p.returncode == 2 and p.stderr == "hil: --live-write, --live-allow-origin: only with --live\n"
    p = hil("run", "--profile", "forklift", "--bus", "virtual", "--duration", "0.1", "--no-rt",
            "--live", "127.0.0.1:0", "--live-allow-origin", "app.foxglove.dev")
    assert p.returncode == 2 and p.stderr.splitlines()[-1].startswith(
        "hil: --live: 'app.foxglove.dev': expected an origin, SCHEME://HOST[:PORT]"), p.stderr


# ---------------------------------------------------------------- the control socket
class _Port:
    """The least of a bridge's port (hil.runtime.bridge.BridgePort) a Control needs."""
    period_s, outputs, inputs, sensor_slots, n_sensor_values, k = 1e-3, (), (), {}, 0, 0

    def __init__(self):
        self.paused = []

    def pause(self, until_k):
        self.paused.append(until_k)

    def event(self, *a, **kw):
        pass


def test_control_socket_is_the_owners_only_and_its_folder_checked(tmp_path):
    old = os.umask(0o000)             # even under the most permissive umask
    try:
        srv = ControlServer(Control(_Port()), tmp_path / "c.sock").start()
    finally:
        os.umask(old)
    try:
        mode = stat.S_IMODE(os.stat(tmp_path / "c.sock").st_mode)
        assert stat.S_ISSOCK(os.stat(tmp_path / "c.sock").st_mode) and mode == 0o600, oct(mode)
    finally:
        srv.close()
    open_dir = tmp_path / "shared"
    open_dir.mkdir()
    open_dir.chmod(0o777)             # any user could swap the socket for their own
    # the library names the socket, not a flag (hil run words it --control, tested below)
    with pytest.raises(HilError, match=r"^control socket .*shared/c\.sock: its folder .* is writable by every user"):
        ControlServer(Control(_Port()), open_dir / "c.sock")
    assert not (open_dir / "c.sock").exists()


# ---------------------------------------------------------------- a real run
def hil(*args, **kw):
    return subprocess.run([sys.executable, "-m", "hil.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, **kw)


class Run:
    def __init__(self, tmp: Path, live: str, *extra, duration: float = 90.0):
        self.sock, self.events = tmp / "c.sock", tmp / "ev.jsonl"
        cmd = [sys.executable, "-m", "hil.cli", "run", "--profile", "forklift", "--bus", "virtual",
               "--channel", f"sec-{uuid.uuid4().hex[:8]}", "--duration", str(duration), "--no-rt",
               "--control", str(self.sock), "--events-file", str(self.events), "--live", live, *extra]
        self.p = subprocess.Popen(cmd, cwd=ROOT, stderr=subprocess.PIPE, text=True)
        end = time.monotonic() + 180
        self.line = ""
        for line in self.p.stderr:
            if "live view" in line and "Foxglove at" in line:   # not the simulated-time note
                self.line = line
            if self.line and " period " in line:        # the second line: the loop starts
                break
            assert time.monotonic() < end, "hil run --live did not start"
        m = re.search(r"Foxglove at (ws://\S+), the page at (http://\S+)", self.line)
        assert m, self.line
        self.url, self.page = m.group(1), m.group(2)
        u = urllib.parse.urlsplit(self.url)
        self.port = u.port
        self.http_port = urllib.parse.urlsplit(self.page).port
        self.token = urllib.parse.parse_qs(u.query).get("token", [None])[0]
        self.base = f"ws://127.0.0.1:{self.port}/"
        # the rest of its stderr (the summary at the end) read on, so the run never blocks
        self.rest: list[str] = []
        threading.Thread(target=lambda: self.rest.extend(self.p.stderr), daemon=True).start()
        while not self.sock.exists():
            assert self.p.poll() is None and time.monotonic() < end
            time.sleep(0.05)

    def read(self) -> dict:
        with ControlClient(self.sock, timeout=30) as c:
            return c.call("read")

    def evs(self, kind: str) -> list[dict]:
        if not self.events.exists():
            return []
        return [e for e in map(json.loads, self.events.read_text().splitlines()) if e["kind"] == kind]

    def stop(self):
        if self.p.poll() is None:
            with ControlClient(self.sock, timeout=30) as c:
                c.request({"op": "stop"})
            try:
                self.p.wait(30)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()


def wait_for(fn, timeout: float, what: str):
    end = time.monotonic() + timeout
    last = None
    while time.monotonic() < end:
        last = fn()
        if last:
            return last
        time.sleep(0.1)
    raise AssertionError(f"{what}: not within {timeout:g} s (last: {last!r})")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    r = Run(tmp_path_factory.mktemp("sec"), "127.0.0.1:0", duration=90.0)
    yield r
    r.stop()


async def connect(url: str, **kw):
    ws = await websockets.connect(url, subprotocols=SUBPROTOCOLS, open_timeout=20, **kw)
    info = json.loads(await ws.recv())
    assert info["op"] == "serverInfo"
    return ws, info


async def set_param(ws, name, value, wait_s: float = 1.5) -> list[dict]:
    """Send a change; the text messages that come back within ``wait_s``."""
    await ws.send(json.dumps({"op": "setParameters", "id": f"t-{name}",
                              "parameters": [{"name": name, "value": value}]}))
    got, end = [], time.monotonic() + wait_s
    while time.monotonic() < end:
        try:
            m = await asyncio.wait_for(ws.recv(), max(0.05, end - time.monotonic()))
        except asyncio.TimeoutError:
            break
        if isinstance(m, str):
            got.append(json.loads(m))
    return got


def test_the_start_line_carries_the_token_in_both_urls(run):
    assert "steering with the token" in run.line and run.token and len(run.token) >= 32
    assert run.url == f"ws://127.0.0.1:{run.port}/?token={run.token}"
    assert run.page == f"http://127.0.0.1:{run.http_port}/#token={run.token}"


def test_foreign_origin_and_foreign_host_are_refused_and_change_nothing(run):
    before = run.read()

    async def attempts():
        # a page of another site, with the token even: 403 before any WebSocket exists
        with pytest.raises(InvalidStatus) as e:
            await connect(run.url, additional_headers={"Origin": EVIL})
        assert e.value.response.status_code == 403
        # DNS rebinding: the browser names the attacker's host, the socket is ours
        s = socket.create_connection(("127.0.0.1", run.port))
        with pytest.raises(InvalidStatus) as e:
            await connect(f"ws://rebind.evil.example:{run.port}/?token={run.token}", sock=s)
        assert e.value.response.status_code == 403
    asyncio.run(attempts())
    # the page's server too: a foreign Host or Origin gets 403, not the page or live.json
    for headers in ({"Host": f"rebind.evil.example:{run.http_port}"},
                    {"Host": f"127.0.0.1:{run.http_port}", "Origin": EVIL}):
        c = http.client.HTTPConnection("127.0.0.1", run.http_port, timeout=10)
        c.putrequest("GET", "/live.json", skip_host=True)
        for k, v in headers.items():
            c.putheader(k, v)
        c.endheaders()
        r = c.getresponse()
        assert r.status == 403 and b"parameters" not in r.read(), headers
        c.close()
    c = http.client.HTTPConnection("127.0.0.1", run.http_port, timeout=10)
    c.request("GET", "/live.json")
    r = c.getresponse()
    assert r.status == 200 and "param.load.payload" in json.loads(r.read())["parameters"]
    c.close()
    ev = wait_for(lambda: len(run.evs("live_refused")) >= 4 and run.evs("live_refused"), 10,
                  "four live_refused events")
    errors = [e["error"] for e in ev]
    assert sum("foreign Origin 'http://evil.example'" in x for x in errors) == 2, errors
    assert sum("foreign Host 'rebind.evil.example" in x for x in errors) == 2, errors
    after = run.read()
    assert after["tunable"] == before["tunable"] and after["faults"] == before["faults"] == {}
    assert not run.evs("control")


def test_without_the_token_no_parameters_and_no_write(run):
    before = run.read()

    async def tokenless():
        out = {}
        for label, url in (("none", run.base), ("wrong", run.base + "?token=" + "x" * 32),
                           ("foxglove-app", run.base)):
            kw = {"additional_headers": {"Origin": FOXGLOVE_APP}} if label == "foxglove-app" else {}
            ws, info = await connect(url, **kw)
            got = await set_param(ws, "fault.p_cyl.open_wire", True)
            got += await set_param(ws, "param.load.payload", 250.0)
            await ws.close()
            out[label] = (info["capabilities"], got)
        return out
    for label, (caps, got) in asyncio.run(tokenless()).items():
        assert "parameters" not in caps, (label, caps)
        refusals = [m for m in got if m["op"] == "status" and m["level"] == 2]
        assert len(refusals) == 2 and "parameters" in refusals[0]["message"], (label, got)
        assert not any(m["op"] == "parameterValues" for m in got), (label, got)
    # a client with the token, after them: its change is applied (the bench is listening)
    async def with_token():
        ws, info = await connect(run.url)
        assert "parameters" in info["capabilities"]
        await set_param(ws, "fault.p_pump.open_wire", True, wait_s=0.2)
        await ws.close()
    asyncio.run(with_token())
    wait_for(lambda: "p_pump" in run.read()["faults"], 15, "the token's fault applied")
    after = run.read()
    assert "p_cyl" not in after["faults"] and after["tunable"] == before["tunable"]
    assert any("not the run's" in e["error"] for e in run.evs("live_refused"))
    assert hil("ctl", "--socket", str(run.sock), "clear", "p_pump").returncode == 0


def test_a_write_through_the_live_view_is_bounded_like_hil_ctl(run):
    async def go():
        ws, _ = await connect(run.url)
        await set_param(ws, "param.load.payload", 99999.0, wait_s=0.2)
        await set_param(ws, "param.load.payload", 1500.0, wait_s=0.2)
        await ws.close()
    asyncio.run(go())
    wait_for(lambda: run.read()["tunable"]["load.payload"] == 1500.0, 15, "payload 1500 kg")
    refused = wait_for(lambda: [e for e in run.evs("live_refused") if e.get("name") == "param.load.payload"],
                       10, "the refusal of 99999 kg")
    assert refused[0]["error"] == "set: load.payload: 99999 kg out of bounds (>= 0, <= 10000 kg)"
    assert [e["value"] for e in run.evs("control") if e.get("name") == "load.payload"] == [1500.0]


@pytest.mark.parametrize("args, line", [
    (("set", "load.payload", "99999kg"), "hil: ctl: set: load.payload: 99999 kg out of bounds (>= 0, <= 10000 kg)"),
    (("force", "speed_ref", "1e30"), "hil: ctl: force: speed_ref: 1e+30 rad/s out of bounds (>= -471, <= 471 rad/s)"),
    (("force", "valve_open", "2"), "hil: ctl: force: valve_open: 2 - out of bounds (>= 0, <= 1 -)"),
    (("pause-link", "1e9"), "hil: ctl: pause_link: 1e+09 s out of bounds (>= 0, <= 90 s; the run's duration)"),
    (("pause-link", "91"), "hil: ctl: pause_link: 91 s out of bounds (>= 0, <= 90 s; the run's duration)"),
])
def test_hil_ctl_writes_are_bounded(run, args, line):
    before = run.read()
    p = hil("ctl", "--socket", str(run.sock), *args)
    assert p.returncode == 2 and p.stderr == line + "\n", p.stderr
    after = run.read()
    assert after["tunable"] == before["tunable"] and after["forced"] == {} and not after["link_paused"]


def test_hil_ctl_writes_within_bounds_are_applied(run):
    assert hil("ctl", "--socket", str(run.sock), "force", "speed_ref", "471").returncode == 0
    assert run.read()["forced"] == {"speed_ref": 471.0}
    assert hil("ctl", "--socket", str(run.sock), "release").returncode == 0
    assert hil("ctl", "--socket", str(run.sock), "pause-link", "0.05").returncode == 0


def test_pause_link_without_a_run_duration_has_a_stated_maximum():
    from hil.runtime.control import MAX_PAUSE_S
    port = _Port()
    ctl = Control(port, history_s=0)
    with pytest.raises(HilError, match=rf"<= {MAX_PAUSE_S:g} s; the stated maximum"):
        ctl._op_pause_link({"op": "pause_link", "seconds": 1e9}, 0)
    assert ctl._op_pause_link({"op": "pause_link", "seconds": MAX_PAUSE_S}, 0)["seconds"] == MAX_PAUSE_S
    assert port.paused == [int(round(MAX_PAUSE_S / 1e-3))]


# ---------------------------------------------------------------- beyond loopback
@pytest.mark.parametrize("write", [False, True])
def test_bound_to_all_addresses_is_read_only_unless_live_write(tmp_path, write):
    r = Run(tmp_path, "0.0.0.0:0", *(["--live-write"] if write else []), duration=60.0)
    try:
        if write:
            assert "steering with the token" in r.line and "beyond loopback" in r.line and r.token
            token = r.token
        else:
            assert "read-only (bound beyond loopback" in r.line and r.token is None
            token = "guess"            # no token is printed, none would do

        async def go():
            ws, info = await connect(f"{r.base}?token={token}")
            got = await set_param(ws, "param.load.payload", 1234.0, wait_s=0.5)
            await ws.close()
            return info["capabilities"], got
        caps, got = asyncio.run(go())
        if write:
            assert "parameters" in caps
            wait_for(lambda: r.read()["tunable"]["load.payload"] == 1234.0, 15, "the change")
        else:
            assert "parameters" not in caps
            assert any(m["op"] == "status" and m["level"] == 2 for m in got), got
            time.sleep(0.5)
            assert r.read()["tunable"]["load.payload"] == 920.0
            assert not r.evs("control")
    finally:
        r.stop()

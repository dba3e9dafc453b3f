"""Benchmark of the live view (issue 19): what ``--live`` with one connected client costs
the loop, and how many messages a client receives.

One run of the demo (the bridge and the reference controller in real time, one
lift-hold-lower cycle) without ``--live``, then one with ``--live`` and one client (the
``websockets`` library in its own process, subscribed to every topic, reading as fast as it
can), repeated ``HIL_BENCH_LIVE_PAIRS`` times (default 1), alternating, so the machine's
other load falls on both alike. Figures (p99 over each run's cycles, the median of the pairs):

- ``live_tet_p99_off_us``, ``live_tet_p99_on_us``, ``live_tet_p99_ratio`` (goal <= 1.10);
- ``live_lateness_p99_off_us``, ``live_lateness_p99_on_us``, ``live_lateness_p99_ratio``
  (goal <= 1.10);
- ``live_client_msgs_per_s_max``: the most messages the client received in one second,
  ``live_client_msgs_per_s_mean`` over the run; ``live_served_msgs_per_s``: what the server
  sent to subscribers per second of the run (the client gets fewer when it cannot keep up:
  the server drops its oldest messages beyond a backlog of 1024);
- ``live_feed_dropped``: batches the bridge's side dropped because the live server fell
  behind (goal 0).

The command: ``hil bench --only live`` (docs/benchmarks.md; the live view: docs/live.md).
"""

from __future__ import annotations

import asyncio
import json
import os
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from hil.procs import Child  # noqa: E402  (after the path set-up)

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def _free_pair() -> int:
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            p = s.getsockname()[1]
        with socket.socket() as s2:
            try:
                s2.bind(("127.0.0.1", p + 1))
            except OSError:
                continue
        return p
    raise RuntimeError("no two free TCP ports in a row")


def _demo(out: Path, live_port: int | None) -> Child:
    cmd = [sys.executable, "-m", "hil.cli", "demo", "--out", str(out)]
    if live_port is not None:
        cmd += ["--live", f"127.0.0.1:{live_port}"]
    return Child("hil demo", cmd, log=out.with_suffix(".stderr"), cwd=ROOT).start()


def _timing(out: Path) -> dict:
    b = json.loads((out / "bridge.json").read_text())
    return {"tet": b["timing"]["tet_p99_us"], "late": b["timing"]["lateness_p99_us"],
            "live": b.get("live"), "sim_s": b["sim_time_s"]}


def run() -> dict:
    pairs = int(os.environ.get("HIL_BENCH_LIVE_PAIRS", "1"))
    off, on, client = [], [], []
    with tempfile.TemporaryDirectory() as td:
        for i in range(pairs):
            o = Path(td) / f"off{i}"
            p = _demo(o, None)
            try:
                rc = p.wait(600.0)
            finally:
                p.stop()
            if rc:
                print(f"  (demo failed: {p.why()[-300:]})")
                return {}
            off.append(_timing(o))
            o = Path(td) / f"on{i}"
            port = _free_pair()
            p = _demo(o, port)
            cl = Child("live client", [sys.executable, __file__, "--client", f"ws://127.0.0.1:{port}",
                                       str(Path(td) / f"client{i}.json")], cwd=ROOT).start()
            try:
                rc = p.wait(600.0)
                cl.stop(grace_s=30.0, first=None)    # it ends when the demo's server goes away
            finally:
                cl.stop(grace_s=1.0)
                p.stop()
            if rc:
                print(f"  (demo --live failed: {p.why()[-300:]})")
                return {}
            on.append(_timing(o))
            client.append(json.loads((Path(td) / f"client{i}.json").read_text()))
    med = statistics.median
    res = {"live_tet_p99_off_us": med(x["tet"] for x in off), "live_tet_p99_on_us": med(x["tet"] for x in on),
           "live_lateness_p99_off_us": med(x["late"] for x in off),
           "live_lateness_p99_on_us": med(x["late"] for x in on)}
    res["live_tet_p99_ratio"] = round(res["live_tet_p99_on_us"] / res["live_tet_p99_off_us"], 3)
    if res["live_lateness_p99_off_us"] > 0:
        res["live_lateness_p99_ratio"] = round(res["live_lateness_p99_on_us"] / res["live_lateness_p99_off_us"], 3)
    res["live_client_msgs_per_s_max"] = max(c["max_per_s"] for c in client)
    res["live_client_msgs_per_s_mean"] = round(med(c["mean_per_s"] for c in client), 1)
    res["live_served_msgs_per_s"] = round(med(x["live"]["written"] / x["sim_s"] for x in on), 1)
    res["live_feed_dropped"] = max(x["live"]["dropped"] for x in on)
    res["live_pairs"] = pairs
    return res


# ---------------------------------------------------------------- the client process
async def _client(url: str, out: str) -> None:
    import websockets            # the test extra; only the client process needs it
    end = time.monotonic() + 120
    while True:
        try:
            ws = await websockets.connect(url, subprotocols=SUBPROTOCOLS, max_size=None)
            break
        except OSError:
            if time.monotonic() > end:
                raise
            await asyncio.sleep(0.1)
    per_s: dict[int, int] = {}
    n = 0
    t0 = None
    subscribed: set[int] = set()
    try:
        async for m in ws:
            if isinstance(m, str):
                o = json.loads(m)
                if o.get("op") == "advertise":
                    new = [c["id"] for c in o["channels"] if c["id"] not in subscribed]
                    subscribed.update(new)
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions":
                                              [{"id": c, "channelId": c} for c in new]}))
                continue
            now = time.monotonic()
            if t0 is None:
                t0 = now
            n += 1
            s = int(now - t0)
            per_s[s] = per_s.get(s, 0) + 1
    except Exception:
        pass                     # the demo ended: the server went away
    full = [v for k, v in per_s.items() if 0 < k < max(per_s, default=0)]   # whole seconds
    Path(out).write_text(json.dumps({"received": n, "max_per_s": max(full or [0]),
                                     "mean_per_s": (sum(full) / len(full)) if full else 0.0}))


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--client":
        asyncio.run(_client(sys.argv[2], sys.argv[3]))
    else:
        print(json.dumps(run(), indent=2))

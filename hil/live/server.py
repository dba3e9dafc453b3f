"""The live server process (``python -m hil.live.server``), started by
:class:`hil.live.feed.LiveFeed`: it reads the bridge's records from its stdin (the pipe
protocol of hil.io.mcap_writer: length-prefixed pickled batches) and serves them

- over the Foxglove WebSocket protocol (``foxglove.websocket.v1``, with ``foxglove-sdk``'s
  server) on ``--host``/``--port``: the topics of the MCAP log (``/can/rx``, ``/can/tx``,
  ``/can/signals/<FRAME>``, ``/plant/state``, ``/plant/energy``, ``/events``), JSON-encoded
  with the same JSON schemas, plus ``/log`` (each event as Foxglove's well-known
  ``foxglove.Log``) and ``/bench/state`` (hil.live.feed.bench_state); and the parameters
  (faults, tunable plant parameters, controller targets; hil.live.params) with Foxglove's
  parameter capability; the reference controller's targets (``ecu.<NAME>``) join them
  once it has connected to the bench (hil.runtime.ecu_link);
  the port is hil.live.guard's front: Origin and Host checked, then the connection passed
  to the SDK's watching server (no parameters) or, with the run's token (the environment's
  ``HIL_LIVE_TOKEN``; ``?token=`` in the URL), its steering server;
- over HTTP on ``--http-port`` (default: the WebSocket port + 1): the page
  (hil/live/static/index.html, with uPlot) and ``/live.json`` (where the WebSocket is, the
  profile, the channels and parameters).

``/plant/state/plot`` is ``/plant/state`` thinned to ``PAGE_RATE_HZ`` for the page (and
any client that only plots).

A message is encoded only when a client subscribes to its topic. Each client has a bounded
backlog (``BACKLOG`` messages, the SDK's ``message_backlog_size``): a client that stops
reading loses its oldest messages, it never holds up this process. If this process itself
falls behind, the bridge's side drops whole batches and counts them (hil.live.feed).

A client's parameter change is not applied here: it goes to the bridge as a JSON line on
stdout (``{"op": "request", "request": {...}}``) and is applied there at a cycle boundary
(the control path, hil.runtime.control); the values clients see are the bench's, published
when ``/bench/state`` shows them changed. Its first two stdout lines are ``ready`` and
``{"ws_port": .., "http_port": .., "steering": ..}``, its last its stats (JSON); a
refused connection or change is a line ``{"op": "event", "event": {...}}``. It ignores SIGINT, SIGTERM
and SIGHUP and ends when its stdin closes, as the MCAP writer does.
"""

from __future__ import annotations

import argparse
import http.server
import json
import os
import signal
import socket
import sys
import threading
import time
from functools import partial
from pathlib import Path

import foxglove
from foxglove.channels import LogChannel
from foxglove.messages import Log, LogLevel, Timestamp
from foxglove.websocket import Capability, Parameter

from hil.io.mcap_records import (EVENT_SCHEMA, FRAME_SCHEMA, LOG_LEVELS, LOG_NAME, LOG_TOPIC,
                                 event_level, event_message, frame_json, infer_schema,
                                 record_encoder, take_batches)
from hil.io.mcap_writer import _writer_priority
from hil.live.guard import TOKEN_ENV, TOKEN_PARAM, Front, Policy, internal_address
from hil.live.params import ecu_parameters, values_from_state

STATIC = Path(__file__).resolve().parent / "static"
BACKLOG = 1024           # messages queued per client before its oldest are dropped
# /plant/state again at PAGE_RATE_HZ (every n-th sample): what a plot needs, and what a
# browser on a busy machine can decode in time (1 kHz of JSON puts a page seconds behind)
PAGE_TOPIC = "/plant/state/plot"
PAGE_RATE_HZ = 50.0
# foxglove.LogLevel by its number (hil.io.mcap_records.event_level), the SDK's enum
_LEVEL = {v: getattr(LogLevel, n.capitalize()) for n, v in LOG_LEVELS.items()}
REFUSALS_LOGGED = 50     # refused connections and changes booked as events; the rest counted


class Out:
    """Lines on stdout for the bridge, from any thread (the SDK calls back in its own)."""

    def __init__(self):
        self.lock = threading.Lock()

    def say(self, obj) -> None:
        with self.lock:
            try:
                sys.stdout.write((obj if isinstance(obj, str) else json.dumps(obj)) + "\n")
                sys.stdout.flush()
            except (BrokenPipeError, OSError):
                pass


class Listener(foxglove.websocket.ServerListener):
    """Parameters of the steering server: read from the bench's last state; a change goes
    to the bridge, from a client the front vouched for (hil.live.guard: its first request
    carried the run's token) and from no other."""

    def __init__(self, live: "Live", policy: Policy):
        self.live = live
        self.policy = policy
        self.steering: set[int] = set()     # the ids of the clients that gave the token

    def on_get_parameters(self, client, param_names, request_id=None):
        vals = self.live.param_values()
        names = param_names or list(vals)
        return [Parameter(n, value=vals[n]) for n in names if n in vals]

    def on_set_parameters(self, client, parameters, request_id=None):
        cid = getattr(client, "id", None)
        changes = []
        for p in parameters:
            if p.name == TOKEN_PARAM:
                if self.policy.token_ok(p.get_value()):
                    self.steering.add(cid)
            else:
                changes.append(p)
        if changes and cid not in self.steering:
            self.live.refused({"server": "websocket", "client": cid,
                               "name": ",".join(p.name for p in changes),
                               "error": "a change without the run's token: refused"})
            changes = []
        for p in changes:
            self.live.out.say({"op": "request", "request": {
                "op": "set_parameter", "name": p.name, "value": p.get_value(),
                "client": cid}})
        # the bench's values until the change is applied (then published to everyone)
        vals = self.live.param_values()
        return [Parameter(p.name, value=vals[p.name]) for p in parameters if p.name in vals]


class Live:
    def __init__(self, out: Out):
        self.out = out
        self.channels: dict[str, foxglove.Channel] = {}
        self.schemas: dict[str, dict] = {"/can/rx": FRAME_SCHEMA, "/can/tx": FRAME_SCHEMA,
                                         "/events": EVENT_SCHEMA}
        self.log_channel = LogChannel(LOG_TOPIC)
        self.encode = record_encoder()
        self.base_ns = time.time_ns()        # the loop clock's 0 in wall time
        self.meta: dict = {}
        self.params: dict = {}               # hil.live.params.describe(): name -> spec
        self._values: dict = {}
        self._lock = threading.Lock()
        self.server = None                   # the steering SDK server (None: nobody steers)
        self.servers: list = []              # every SDK server (watching, steering)
        self.front: Front | None = None
        self.refusals = 0
        self.received = 0
        self.published = 0
        self.last_t_ns = 0
        self.state: dict = {}
        self.page_every = 1
        self._n_state = 0

    # -- refusals
    def refused(self, info: dict) -> None:
        """A refused connection or change: an event of the bench (``live_refused``), the
        first REFUSALS_LOGGED of them; all are counted (the stats' ``refused``)."""
        self.refusals += 1
        if self.refusals <= REFUSALS_LOGGED:
            self.out.say({"op": "event", "event": {
                **{k: v for k, v in info.items() if v is not None},
                **({"note": "further refusals are counted only"}
                   if self.refusals == REFUSALS_LOGGED else {})}})

    # -- parameters
    def param_values(self) -> dict:
        with self._lock:
            return dict(self._values)

    def _update_params(self, values: dict) -> None:
        with self._lock:
            changed = {n: v for n, v in values.items() if self._values.get(n, object()) != v}
            self._values.update(changed)
        if changed and self.server is not None:
            self.server.publish_parameter_values(
                [Parameter(n, value=v) for n, v in changed.items()])

    # -- records
    def init(self, item: dict) -> None:
        self.meta = item.get("metadata", {}).get("hil", {})
        self.base_ns = time.time_ns()
        try:
            rate = float(self.meta.get("state_rate_hz", PAGE_RATE_HZ))
        except ValueError:
            rate = PAGE_RATE_HZ
        self.page_every = max(1, int(round(rate / PAGE_RATE_HZ)))
        try:
            self.params = json.loads(self.meta.get("live_params", "{}"))
        except ValueError:
            self.params = {}
        self._update_params({n: p.get("value") for n, p in self.params.get("parameters", {}).items()})

    def channel(self, topic: str, rec) -> foxglove.Channel:
        ch = self.channels.get(topic)
        if ch is None:
            sch = self.schemas.get(topic) or infer_schema(rec, "hil" + topic.replace("/", "."))
            ch = self.channels[topic] = foxglove.Channel(topic, schema=sch, message_encoding="json")
        return ch

    def frame(self, r: tuple) -> None:
        t_ns, aid, ext, dlc, data, tx, is_fd = r
        topic = "/can/tx" if tx else "/can/rx"
        ch = self.channels.get(topic) or self.channel(topic, None)
        if ch.has_sinks():
            ch.log(frame_json(t_ns, aid, ext, dlc, data, tx, is_fd), log_time=self.base_ns + t_ns)
            self.published += 1

    def record(self, topic: str, t_ns: int, rec: dict) -> None:
        self.last_t_ns = t_ns
        if topic == "/bench/state":
            self.state = rec
            # the reference controller's targets, once it has connected to the bench
            params = self.params.setdefault("parameters", {})
            for n, spec in ecu_parameters(rec.get("ecu")).items():
                params.setdefault(n, spec)
            if self.params.get("from_state"):
                self._update_params(values_from_state(self.params, rec))
        ch = self.channels.get(topic) or self.channel(topic, rec)
        if ch.has_sinks():
            ch.log(self.encode(rec), log_time=self.base_ns + t_ns)
            self.published += 1
        if topic == "/plant/state":
            # every n-th sample again on PAGE_TOPIC, for clients that plot, not analyse
            self._n_state += 1
            if self._n_state >= self.page_every:
                self._n_state = 0
                pch = self.channels.get(PAGE_TOPIC) or self.channel(PAGE_TOPIC, rec)
                if pch.has_sinks():
                    pch.log(self.encode(rec), log_time=self.base_ns + t_ns)
                    self.published += 1
        if topic == "/events":
            self.event_log(t_ns, rec)

    def event_log(self, t_ns: int, rec: dict) -> None:
        """An event as ``foxglove.Log`` on ``/log`` (Foxglove's Log panel shows it)."""
        ts = self.base_ns + t_ns
        level = _LEVEL[event_level(str(rec.get("kind", "")))]
        self.log_channel.log(Log(timestamp=Timestamp(sec=ts // 1_000_000_000, nsec=ts % 1_000_000_000),
                                 level=level, message=event_message(rec), name=LOG_NAME),
                             log_time=ts)
        self.published += 1

    def batch(self, batch: list) -> None:
        for r in batch:
            if type(r) is tuple and len(r) == 7:
                self.received += 1
                self.frame(r)
            elif type(r) is dict:
                if r.get("op") == "init":
                    self.init(r)
                elif r.get("op") == "schema":
                    self.schemas[r["topic"]] = r["schema"]
            else:
                self.received += 1
                self.record(*r)

    def page_info(self) -> dict:
        return {"ws_port": self.front.port if self.front else None,
                "profile": self.meta.get("profile"), "rig": self.meta.get("rig"),
                "channels": [c for c in self.meta.get("channels", "").split(",") if c],
                "inputs": [c for c in self.meta.get("inputs", "").split(",") if c],
                "channel_units": json.loads(self.meta.get("channel_units", "{}") or "{}"),
                "parameters": self.params.get("parameters", {}),
                "faults": self.params.get("faults", {})}


def http_server(live: Live, policy: Policy, host: str, port: int) -> http.server.ThreadingHTTPServer:
    """The page and /live.json, in a daemon thread; a request with a foreign Host or Origin
    (hil.live.guard.Policy) gets 403 and is reported."""

    class Handler(http.server.SimpleHTTPRequestHandler):
        def _refused(self) -> bool:
            headers = {}
            for name, value in self.headers.items():
                headers.setdefault(name.lower(), []).append(value)
            why = policy.refusal(headers, policy.http_port)
            if why is None:
                return False
            body = f"403 Forbidden: {why}\n".encode()
            self.send_response(403)
            self.send_header("Content-Type", "text/plain; charset=utf-8")
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Connection", "close")
            self.end_headers()
            self.wfile.write(body)
            live.refused({"server": "http", "peer": f"{self.client_address[0]}:{self.client_address[1]}",
                          "error": why, "origin": self.headers.get("Origin"),
                          "host_header": self.headers.get("Host"), "path": self.path[:200]})
            return True

        def do_HEAD(self):
            if not self._refused():
                super().do_HEAD()

        def do_GET(self):
            if self._refused():
                return
            if self.path.split("?")[0] == "/live.json":
                body = json.dumps(live.page_info()).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Cache-Control", "no-store")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)
                return
            super().do_GET()

        def log_message(self, *a):      # no access log on stderr (the bridge's terminal)
            pass

    family = socket.AF_INET6 if ":" in host else socket.AF_INET

    class Server(http.server.ThreadingHTTPServer):
        address_family = family

    srv = Server((host, port), partial(Handler, directory=str(STATIC)))
    srv.daemon_threads = True
    threading.Thread(target=srv.serve_forever, name="live-http", daemon=True).start()
    return srv


def pump(live: Live, fd: int) -> int:
    """Read batches until end-of-file; the bytes left unparsed."""
    rbuf = bytearray()
    while True:
        chunk = os.read(fd, 1 << 20)
        if not chunk:
            return len(rbuf)
        rbuf += chunk
        for batch in take_batches(rbuf):
            live.batch(batch)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="live server process (started by hil.live.feed.LiveFeed)")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8765)
    ap.add_argument("--http-port", type=int, default=None)
    ap.add_argument("--name", default="hil")
    ap.add_argument("--avoid-cpu", type=int, default=None)
    ap.add_argument("--write", action="store_true",
                    help="steering with the token also when bound beyond loopback")
    ap.add_argument("--allow-origin", action="append", default=[])
    a = ap.parse_args(argv)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    _writer_priority(a.avoid_cpu)
    out = Out()
    live = Live(out)
    foxglove.set_log_level("ERROR")
    # the run's token comes in the environment (never on a command line others can read)
    policy = Policy(a.host, os.environ.get(TOKEN_ENV) or None, a.write, a.allow_origin)
    try:
        # the SDK's servers, on a loopback address of their own; the public port is the
        # front's (hil.live.guard: Origin, Host and token checked there)
        inner = internal_address()
        watch = foxglove.start_server(name=a.name, host=inner, port=0,
                                      message_backlog_size=BACKLOG)
        live.servers.append(watch)
        steer = None
        if policy.steering:
            steer = live.server = foxglove.start_server(
                name=a.name, host=inner, port=0, capabilities=[Capability.Parameters],
                server_listener=Listener(live, policy), message_backlog_size=BACKLOG)
            live.servers.append(steer)
        front = live.front = Front(policy, a.host, a.port, (inner, watch.port),
                                   (inner, steer.port) if steer else None, on_refused=live.refused)
        policy.ws_port = front.port
        http_port = a.http_port if a.http_port is not None else (front.port + 1 if a.port else 0)
        httpd = http_server(live, policy, a.host, http_port)
        policy.http_port = httpd.server_address[1]
        front.start()
    except Exception as e:             # the port is taken, the host is not ours
        out.say({"error": str(e) or type(e).__name__})
        return 1
    out.say("ready")
    out.say({"ws_port": front.port, "http_port": httpd.server_address[1],
             "steering": policy.steering})
    rest = pump(live, sys.stdin.buffer.fileno())
    httpd.shutdown()
    front.stop()
    for srv in live.servers:
        srv.stop()
    out.say({"written": live.published, "received": live.received, "topics": len(live.channels) + 1,
             "end_s": live.last_t_ns * 1e-9, "cpu_s": time.process_time(),
             "connections": front.connections, "refused": live.refusals,
             **({"trailing_bytes_lost": rest} if rest else {})})
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The loop side of the live view (``hil run --live``): what the bridge hands its logger is
also handed, without blocking, to the live server process (hil.live.server).

:class:`LiveFeed` is an :class:`hil.io.mcap_log.McapLogger` whose child process is the live
server instead of the MCAP writer: the same non-blocking pipe of pickled batches, the same
bound (``max_pending_bytes``, 4 MiB here) beyond which new batches are dropped and counted
(``dropped``), never waited for. Encoding to JSON, the WebSocket server and the HTTP page
all run in that process, so they never hold the loop's GIL.

:class:`Tee` is what the bridge sees as its logger when both a log file and the live view
are on: every call goes to both; the log file's failure is the run's (the bridge reports
it), the live server's is only counted. It also adds the topic ``/bench/state`` (running,
safe state, watchdog, counters, active faults, tunable parameters; ``STATE_PERIOD_S``) for
the live view only.

Requests from the live clients (parameters, fault buttons) come back on the server's stdout
as JSON lines; :class:`LiveFeed` reads them in a thread of its own (``on_request``), never
in the loop.
"""

from __future__ import annotations

import json
import logging
import secrets
import sys
import threading

from hil.errors import HilError
from hil.io.mcap_log import McapLogger
from hil.live.guard import TOKEN_ENV, is_loopback
from hil.live.params import ecu_state

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765              # Foxglove's default WebSocket port: the app connects to it as is
LIVE_PENDING_BYTES = 4 << 20     # bound of the loop side's buffer towards the live server
STATE_PERIOD_S = 0.05            # /bench/state every 50 ms of simulated time (20 Hz)

log = logging.getLogger(__name__)


def parse_live(text: str | None) -> tuple[str, int]:
    """``HOST:PORT``, ``PORT``, ``HOST`` or None (the defaults) -> (host, port)."""
    if text is None or text == "":
        return DEFAULT_HOST, DEFAULT_PORT
    host, sep, port = str(text).rpartition(":")
    if not sep:
        host, port = (text, str(DEFAULT_PORT)) if not text.isdigit() else (DEFAULT_HOST, text)
    host = host.strip("[]") or DEFAULT_HOST
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"{text!r}: expected HOST:PORT with PORT 0..65535 (0: a free one)")
    return host, int(port)


class LiveFeed(McapLogger):
    """The live server process and the non-blocking pipe to it.

    ``LiveFeed(host, port, http_port=None, profile=None, dbc_text=None, params=None)``;
    ``start()`` returns once the server listens (``ws_port`` and ``http_port`` are then the
    bound ports, also with port 0). ``params`` is the description of the parameters and
    faults the server offers (hil.live.params). ``on_request`` gets each client request
    (a dict) in the feed's reader thread, ``on_event`` each refusal the server reports.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 http_port: int | None = None, profile=None, dbc_text: str | None = None,
                 params: dict | None = None, name: str = "hil", token: str | None = None,
                 write: bool = False, allow_origins=(), on_request=None, on_event=None, **kw):
        kw.setdefault("max_pending_bytes", LIVE_PENDING_BYTES)
        kw.setdefault("fsync", False)
        super().__init__(f"live-{host}-{port}", profile=profile, dbc_text=dbc_text,
                         metadata={"live_params": json.dumps(params or {})}, **kw)
        self.params = params or {}
        self.host = host
        self.port = int(port)
        self.http_port_wanted = http_port
        self.server_name = name
        self.ws_port: int | None = None
        self.http_port: int | None = None
        self._on_request = on_request
        self._on_event = on_event
        self._reader: threading.Thread | None = None
        self.requests = 0
        # who may steer (hil.live.guard): with the run's token, on loopback or --live-write
        self.token = token or secrets.token_urlsafe(24)
        self.write = bool(write)
        self.allow_origins = list(allow_origins)
        self.steering = is_loopback(host) or self.write

    def _child_command(self) -> list[str]:
        cmd = [sys.executable, "-m", "hil.live.server", "--host", self.host,
               "--port", str(self.port), "--name", self.server_name]
        if self.http_port_wanted is not None:
            cmd += ["--http-port", str(self.http_port_wanted)]
        if self.write:
            cmd.append("--write")
        for o in self.allow_origins:
            cmd += ["--allow-origin", o]
        return cmd

    def _child_env(self) -> dict[str, str]:
        return {TOKEN_ENV: self.token}

    def start(self) -> "LiveFeed":
        # the live server needs no folder: McapLogger.start makes the log's parent (".")
        try:
            super().start()
        except HilError as e:           # "PATH: -: why": the path is no file here
            raise OSError(str(e).split(": -: ", 1)[-1]) from None
        # the server's second line: where it listens (the first was "ready")
        line = self._proc.stdout.readline().decode(errors="replace").strip()
        try:
            where = json.loads(line)
            self.ws_port, self.http_port = int(where["ws_port"]), int(where["http_port"])
            self.steering = bool(where["steering"])
        except (ValueError, KeyError, TypeError):
            self.close()
            raise OSError(f"live server: unexpected answer {line!r}") from None
        self._reader = threading.Thread(target=self._read_requests, name="live-requests",
                                        daemon=True)
        self._reader.start()
        return self

    def on_request(self, fn) -> None:
        self._on_request = fn

    def on_event(self, fn) -> None:
        """``fn(dict)`` for each refusal the server reports (a foreign Origin or Host, a
        change without the token), in the feed's reader thread."""
        self._on_event = fn

    @property
    def _where(self) -> str:
        return f"[{self.host}]" if ":" in self.host else self.host

    @property
    def url(self) -> str:
        """The WebSocket URL without the token: it watches."""
        return f"ws://{self._where}:{self.ws_port}/"

    @property
    def page_url(self) -> str:
        return f"http://{self._where}:{self.http_port}/"

    @property
    def steer_url(self) -> str:
        """The WebSocket URL that steers (the token in its query), or :attr:`url` when
        nobody steers."""
        return self.url + (f"?token={self.token}" if self.steering else "")

    @property
    def steer_page_url(self) -> str:
        """The page's URL with the token in its fragment (the browser never sends it; the
        page passes it on to its WebSocket), or :attr:`page_url`."""
        return self.page_url + (f"#token={self.token}" if self.steering else "")

    def start_line(self) -> str:
        """What ``hil run`` says of the live view: where, and whether it steers."""
        where = f"Foxglove at {self.steer_url}, the page at {self.steer_page_url}"
        if not self.steering:
            return (f"live view, read-only (bound beyond loopback; --live-write to steer "
                    f"with a token): {where}")
        beyond = "" if is_loopback(self.host) else ", bound beyond loopback (--live-write)"
        return f"live view, steering with the token in these URLs, read-only without it{beyond}: {where}"

    def _read_requests(self) -> None:
        """Client requests, one JSON line each, until the server's stats line (its last)."""
        out = self._proc.stdout
        while True:
            line = out.readline()
            if not line:
                return
            try:
                obj = json.loads(line)
            except ValueError:
                continue
            if isinstance(obj, dict) and obj.get("op") == "event":
                fn = self._on_event
                if fn is not None:
                    try:
                        fn(obj.get("event") or {})
                    except Exception as e:          # must not end the reader
                        log.warning("hil: live: event %r: %s", obj.get("event"), e)
                continue
            if not isinstance(obj, dict) or obj.get("op") != "request":
                # the stats line: leave it for close() (McapLogger._read_child reads it)
                self._child = obj if isinstance(obj, dict) else {}
                return
            self.requests += 1
            fn = self._on_request
            if fn is not None:
                try:
                    fn(obj["request"])
                except Exception as e:              # a bad request must not end the reader
                    log.warning("hil: live: request %r: %s", obj.get("request"), e)

    def _read_child(self, timeout: float) -> dict:
        if self._reader is not None:
            self._reader.join(timeout)
        proc = self._proc
        try:
            proc.wait(timeout=timeout)
        except Exception:
            proc.kill()
            proc.wait()
            return {"error": f"the live server did not end within {timeout:g} s"}
        return self._child or {}

    def _error_line(self, timeout: float = 0.05) -> dict:
        return {"error": "the live server process ended"}


def bench_state(snap, t_ns: int, ecu: dict | None = None) -> dict:
    """The bench at ``t_ns`` from a snapshot of its bridge (hil.runtime.bridge.BridgeState):
    running or safe, the watchdog, the counters, active faults, the tunable parameters,
    the network faults active, and ``ecu`` (hil.live.params.ecu_state)."""
    return {"t": t_ns * 1e-9, "k": snap.k - 1,
            "state": "safe" if snap.state else "active", "ever_active": snap.ever_active,
            "cycles_without_command": snap.cycles_without_command,
            "watchdog_cycles": snap.watchdog_cycles,
            "frames_in": snap.frames_in, "frames_out": snap.frames_out,
            "rejected": snap.rejected, "overruns": snap.overruns,
            "tx_failed": snap.tx_failed, "faults": snap.faults,
            "parameters": snap.tunable, "ecu": ecu,
            # the network faults active (hil.runtime.netfaults): [frame, kind] pairs
            "net_faults": [[a["frame"], a["fault"]] for a in snap.net_faults]}


class Tee:
    """The bridge's logger when the live view is on: the log file (or None) and the feed.

    The log file keeps its meaning for the bridge (``path``, ``failed``, ``on_failure``);
    the live feed's own failure is only counted in its stats. ``port`` (the bridge's,
    hil.runtime.bridge.BridgePort) and ``link`` (its ECU link or None) give
    ``/bench/state``; without a port there is none."""

    def __init__(self, log: McapLogger | None, live: LiveFeed, port=None, link=None):
        self.log_file = log
        self.live = live
        if log is not None:
            log.mirror_to(live)
        self.port = port
        self.link = link
        self._next_state_ns = 0
        self._state_ns = int(round(STATE_PERIOD_S * 1e9))

    # what the bridge reads of its logger
    @property
    def path(self):
        return self.log_file.path if self.log_file is not None else self.live.path

    @property
    def failed(self):
        return self.log_file.failed if self.log_file is not None else None

    @property
    def on_failure(self):
        return self.log_file.on_failure if self.log_file is not None else None

    @on_failure.setter
    def on_failure(self, fn):
        if self.log_file is not None:
            self.log_file.on_failure = fn

    # the hot path, never blocking. With a log file, the live server reads the log's own
    # stream (McapLogger.mirror_to: each batch pickled once, offered to both children), and
    # only /bench/state goes to the feed alone; without one, the feed is the logger.
    def _primary(self):
        return self.log_file if self.log_file is not None else self.live

    def log(self, topic, t_ns, record):
        self._primary().log(topic, t_ns, record)

    def log_frame(self, t_ns, arbitration_id, is_extended, dlc, data, direction="rx",
                  name=None, signals=None, fd=False):
        self._primary().log_frame(t_ns, arbitration_id, is_extended, dlc, data, direction,
                                  name, signals, fd)

    def plant_due(self, t_ns):
        return self._primary().plant_due(t_ns) or t_ns >= self._next_state_ns

    def log_plant(self, t_ns, inputs, channels, states=None, energy=None, force=False):
        done = self._primary().log_plant(t_ns, inputs, channels, states, energy, force)
        if self.port is not None and t_ns >= self._next_state_ns:
            self._next_state_ns = t_ns + self._state_ns
            self.live.log("/bench/state", t_ns,
                          bench_state(self.port.snapshot(), t_ns, ecu_state(self.link)))
        return done

    def event(self, t_ns, kind, **fields):
        self._primary().event(t_ns, kind, **fields)

    def schema(self, topic, json_schema):
        self._primary().schema(topic, json_schema)

    def flush(self):
        if self.log_file is not None:
            self.log_file.flush()
        self.live.flush()

    def close(self) -> dict:
        """Close the live feed and then the log; the log's stats (those of the run)."""
        if self.log_file is not None:
            self.log_file.flush()                  # the last batch reaches the feed too
            if self.live in self.log_file.mirrors:
                self.log_file.mirrors.remove(self.live)
        live = self.live.close()
        out = self.log_file.close() if self.log_file is not None else {}
        return {**out, "live": live} if self.log_file is not None else {"live": live}


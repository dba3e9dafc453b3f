"""MCAP logging of a run: one file per run, JSON schema + JSON encoding on every channel.

Foxglove's Plot panel shows any field with no set-up: every topic carries a ``jsonschema``
schema and ``json`` messages; the log time of a message is the loop's clock (ns).

Topics written (the bridge calls the methods named beside them):

=========================  ===========================================  ===================
topic                      content                                      method
=========================  ===========================================  ===================
``/can/rx``, ``/can/tx``   raw frame: t, id, extended, dlc, data        ``log_frame``
                           (base64), dir, fd
``/can/signals/<MSG>``     the bench's values of that frame (the SI     ``log_frame(...,
                           form's units; a command: its inputs)         name=, signals=)``
``/ecu/<FRAME>``           every signal of a frame the ECU sends, in    ``log`` (the bridge,
                           the DBC's own units (status and diagnostic   hil.runtime.
                           frames, unmapped signals too), accepted      ecu_frames)
                           frames only
``/ecu/timing``            each ECU frame's timing against its DBC      ``log`` (hil run's
                           cycle (jitter, missed, bursts), at the end   end)
``/plant/state``           ``{"inputs": {..}, "channels": {..},         ``log_plant``
                           "states": {..}}`` SI, at ``logging.
                           state_rate`` of the profile
``/plant/energy``          energy ledger ``{E_*: J}``, same rate         ``log_plant``
``/loop/timing``           the loop's timing stats                      ``log``
``/events``                ``{"kind": ..., **fields}``: watchdog,       ``event``
                           rejected frames, inserted faults, modes
``/log``                   each event again as Foxglove's well-known    (the writer, from
                           ``foxglove.Log`` (timestamp, level,          ``/events``)
                           message, name, file, line)
=========================  ===========================================  ===================

Any other topic may be logged with ``log(topic, t_ns, dict)``; its schema is inferred from
the first record (or given with ``schema(topic, json_schema)`` before).
The profile (YAML) and the DBC are attachments (``profile.yaml``, ``<name>.dbc``: the bench's
form of the contract, SI units; with an external contract also the ECU team's file as given,
byte for byte, ``ecu/<file name>``, named in metadata ``hil`` ``ecu_contract``); metadata
``hil`` holds the profile name, the clock and the logger settings, metadata ``session`` the
conditions of the run.

Design
------
The writer is its own process (hil.io.mcap_writer, which builds the records with
hil.io.mcap_records) fed through a pipe. The loop side (:class:`McapLogger`) only appends tuples to a list; every
``batch`` (64) records or ``batch_ms`` (2 ms) of record time it pickles the batch and offers
it to the pipe *non-blocking* (small batches: the cost per cycle stays even, instead of a
spike every few tens of milliseconds). Bytes the pipe cannot take stay in a bounded buffer; when that buffer
is full, new batches are dropped and counted (``dropped``), never waited for. JSON
encoding, compression and disk I/O all happen in the writer process, so they never hold the
loop's GIL.

Chunks are ZSTD-compressed and closed every ``chunk_seconds`` (of record time or of wall
time, whichever comes first), then flushed and fsync'ed: a crash loses at most the chunk in
progress (about ``chunk_seconds``) plus what was still in the pipe. If only the bridge
process dies, the writer sees end-of-file on its pipe and finishes the file cleanly.
The writer runs in its own session and ignores SIGINT/SIGTERM/SIGHUP (it ends when its
pipe closes), so a Ctrl-C to the bridge's process group lets the bridge flush everything
first; :func:`install_stop_handlers` gives a caller clean SIGINT/SIGTERM/SIGHUP handling.

A log that fails is never silent: when the writer cannot write (disk full, a file-size
limit, an I/O error) it keeps what it wrote readable, reports why and ends; the logger
notices at its next write (``failed`` holds the reason, ``on_failure(reason)`` is called
once, later records are counted as dropped), and ``close()`` returns the reason as
``error`` with what the file holds (``written``, ``end_s``).
"""

from __future__ import annotations

import atexit
import collections
import fcntl
import json
import os
import pickle
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

from hil.config.schema import LoggingSection, frame_input_units
from hil.errors import HilError
from hil.io.mcap_records import LEN

DEFAULT_STATE_RATE_HZ = LoggingSection.state_rate_hz     # the logging: section's default
PIPE_SIZE = 1 << 20
CONTRACT_MEDIA = {".dbc": "text/x-dbc", ".arxml": "application/xml", ".kcd": "application/xml"}


def logging_settings(profile) -> dict:
    """The profile's checked ``logging:`` section (``Profile.logging``) in SI: state_rate
    (Hz), chunk_seconds (s); the section's defaults without a profile."""
    lg = getattr(profile, "logging", None) or LoggingSection()
    return {"state_rate": lg.state_rate_hz, "chunk_seconds": lg.chunk_s}


class McapLogger:
    """Non-blocking MCAP logger for one run (the loop side; the writer is a child process).

    ``McapLogger(path, profile=None, dbc_text=None, chunk_seconds=None, state_rate=None,
    conditions=None, batch=64, batch_ms=2.0, max_pending_bytes=64 MiB, fsync=True)``; ``start()``, then ``log``,
    ``log_frame``, ``log_plant``, ``event``; ``close()`` returns the stats. ``profile`` is a
    :class:`hil.profiles.Profile` (its YAML becomes an attachment, its ``logging:`` section sets
    the rates) or None. Times are ns of the caller's clock (the loop's monotonic clock).
    """

    def __init__(self, path, profile=None, dbc_text: str | None = None,
                 chunk_seconds: float | None = None, state_rate: float | None = None,
                 conditions: dict | None = None, batch: int = 64,
                 max_pending_bytes: int = 64 << 20, fsync: bool = True, batch_ms: float = 2.0,
                 metadata: dict | None = None):
        self.path = Path(path)
        self.profile = profile
        settings = logging_settings(profile)
        self.chunk_seconds = float(chunk_seconds or settings["chunk_seconds"])
        self.state_rate = float(state_rate or settings["state_rate"])
        self.state_period_ns = int(round(1e9 / self.state_rate))
        self.dbc_text = dbc_text
        self.conditions = conditions or {}
        self.batch_size = int(batch)
        self.batch_ns = int(batch_ms * 1e6)
        self.max_pending = int(max_pending_bytes)
        self.fsync = fsync
        self.extra_metadata = metadata or {}
        self._batch: list = []
        self._pending = bytearray()
        self.mirrors: list[McapLogger] = []  # other children offered the same batches (mirror_to)
        self._blobs = collections.deque()     # [bytes still pending, records] per batch
        self._queued = 0
        self._proc: subprocess.Popen | None = None
        self._fd = -1
        self._closed = False
        self._stats: dict | None = None
        self.logged = 0
        self.dropped = 0
        self.queued_max = 0
        self.pending_max_bytes = 0
        self._batch_t0 = None
        self._next_state_ns = None
        self.stop_requested = False
        self.failed: str | None = None   # why the log stopped being written, once it did
        self.on_failure = None           # called once with that reason (the loop thread)
        self._child: dict = {}           # the writer's last line, once it has ended

    # -- life cycle
    def start(self) -> "McapLogger":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        root = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        env.update(self._child_env())
        cmd = self._child_command()
        try:                        # keep the writer off the loop's CPU when it is pinned
            aff = sorted(os.sched_getaffinity(0))
            if len(aff) == 1:
                cmd += ["--avoid-cpu", str(aff[0])]
        except (AttributeError, OSError):
            pass
        # own session: a Ctrl-C or a signal to the bridge's process group does not reach
        # the writer; it ends when its pipe closes (the bridge closed it, or died)
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      env=env, close_fds=True, start_new_session=True)
        line = self._proc.stdout.readline().decode(errors="replace").strip()
        if line != "ready":
            try:
                why = json.loads(line).get("error", line)
            except ValueError:
                why = line or "the writer process did not start"
            self._proc.wait(timeout=10)
            self._proc = None
            raise HilError(f"{self.path}: -: {why}")
        self._fd = self._proc.stdin.fileno()
        try:
            fcntl.fcntl(self._fd, 1031, PIPE_SIZE)          # F_SETPIPE_SZ
        except OSError:
            pass
        fl = fcntl.fcntl(self._fd, fcntl.F_GETFL)
        fcntl.fcntl(self._fd, fcntl.F_SETFL, fl | os.O_NONBLOCK)
        self._send_control({"op": "init", **self._init_payload()})
        atexit.register(self.close)
        return self

    def _child_env(self) -> dict[str, str]:
        """What the child's environment adds (a subclass's secret: never on its command
        line, which every user of the machine can read)."""
        return {}

    def _child_command(self) -> list[str]:
        """The child process that reads the batches (a subclass may feed another reader of
        the same pipe protocol: hil.live.feed)."""
        return [sys.executable, "-m", "hil.io.mcap_writer", "--writer", str(self.path),
                "--chunk-seconds", repr(self.chunk_seconds)] + ([] if self.fsync else ["--no-fsync"])

    @property
    def writer_pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    def __enter__(self):
        return self.start() if self._proc is None else self

    def __exit__(self, *exc):
        self.close()

    def _init_payload(self) -> dict:
        meta = {"library": "hil-bench-bridge", "clock": "loop monotonic ns",
                "wall_start": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "wall_start_ns_minus_monotonic_ns": str(time.time_ns() - time.monotonic_ns()),
                "chunk_seconds": repr(self.chunk_seconds), "state_rate_hz": repr(self.state_rate)}
        attachments = []
        prof = self.profile
        if prof is not None:
            meta["profile"] = str(getattr(prof, "name", ""))
            meta["rig"] = str(getattr(getattr(prof, "model", None), "name", ""))
            ppath = getattr(prof, "path", None)
            if ppath is not None:
                meta["profile_path"] = str(ppath)
                try:
                    attachments.append(("profile.yaml", "application/yaml", Path(ppath).read_bytes()))
                except OSError:
                    pass
            model = getattr(prof, "model", None)
            if model is not None:
                meta["inputs"] = ",".join(model.inputs)
                meta["channels"] = ",".join(model.channels)
                meta["channel_units"] = json.dumps(dict(model.channel_units))
                iu = getattr(model, "input_units", None)
                if not iu and getattr(prof, "bridge", None) is not None:
                    iu = frame_input_units(prof.bridge.frames)
                meta["input_units"] = json.dumps(dict(iu or {}))
        meta.update({str(k): str(v) for k, v in self.extra_metadata.items()})
        if self.dbc_text:
            name = (meta.get("profile") or "profile") + ".dbc"
            attachments.append((name, "text/x-dbc", self.dbc_text.encode()))
        # the ECU team's own contract file as given, byte for byte, beside the bench's SI
        # form of it above (an external contract: the profile's contract.file)
        src = getattr(getattr(prof, "contract", None), "file", None)
        if src is not None:
            try:
                data = Path(src).read_bytes()
            except OSError:
                data = None
            if data is not None:
                name = "ecu/" + Path(src).name
                meta["ecu_contract"] = name
                attachments.append((name, CONTRACT_MEDIA.get(Path(src).suffix.lower(),
                                                             "application/octet-stream"), data))
        session = {"conditions": json.dumps(self.conditions)}
        return {"metadata": {"hil": meta, "session": session}, "attachments": attachments}

    def close(self) -> dict:
        """Flush everything (this may wait: it is the end of the run) and finish the file.
        Never raises: a failure is the stats' ``error``."""
        if self._closed:
            return self._stats or {}
        self._closed = True
        t_close = time.perf_counter()
        child = self._child
        if self._proc is not None and self._fd >= 0:
            self._push()
        if self._proc is not None and self._fd >= 0:
            try:
                fl = fcntl.fcntl(self._fd, fcntl.F_GETFL)
                fcntl.fcntl(self._fd, fcntl.F_SETFL, fl & ~os.O_NONBLOCK)
                view = memoryview(self._pending)
                while len(view):
                    n = os.write(self._fd, view)
                    view = view[n:]
                view.release()
                self._pending.clear()
            except OSError:
                self._lost()
                child = self._child
        if self._proc is not None and self._fd >= 0:
            try:
                self._proc.stdin.close()
            except OSError:
                pass
            self._fd = -1                # a log() after close() is counted as dropped
            child = self._read_child(timeout=120)
        elif self._proc is not None:
            last = self._read_child(timeout=10)     # reap it; its line may have been read
            child = child or last
        try:
            atexit.unregister(self.close)
        except Exception:           # pragma: no cover
            pass
        self._stats = {"written": int(child.get("written", 0)),
                       "log_copies": int(child.get("log_copies", 0)), "dropped": self.dropped,
                       "logged": self.logged, "queued_max": self.queued_max,
                       "pending_max_bytes": self.pending_max_bytes,
                       "chunks": int(child.get("chunks", 0)), "bytes": int(child.get("bytes", 0)),
                       "topics": int(child.get("topics", 0)),
                       "end_s": float(child.get("end_s", 0.0)),
                       "writer_cpu_s": float(child.get("cpu_s", 0.0)),
                       "close_wait_s": time.perf_counter() - t_close, "path": str(self.path)}
        err = child.get("error") or self.failed
        if err:
            self._stats["error"] = err
        return self._stats

    # -- hot path
    def log(self, topic: str, t_ns: int, record: dict) -> None:
        """Queue ``record`` (a dict of numbers/strings/nested dicts) on ``topic``; never blocks.
        The dict is pickled up to ``batch_ms`` later: do not change it after the call."""
        b = self._batch
        b.append((topic, t_ns, record))
        if self._batch_t0 is None:
            self._batch_t0 = t_ns
        if len(b) >= self.batch_size or t_ns - self._batch_t0 >= self.batch_ns:
            self._push()

    def log_frame(self, t_ns: int, arbitration_id: int, is_extended: bool, dlc: int,
                  data, direction: str = "rx", name: str | None = None,
                  signals: dict | None = None, fd: bool = False) -> None:
        """A raw CAN frame (``direction`` "rx" from the ECU, "tx" to it; ``fd`` a CAN FD
        frame); with ``name`` and ``signals`` (the cantools-decoded frame) also its signals on
        ``/can/signals/<name>``."""
        b = self._batch
        b.append((t_ns, arbitration_id, is_extended, dlc, bytes(data), direction == "tx",
                  bool(fd)))
        if signals is not None:
            b.append(("/can/signals/" + (name or hex(arbitration_id)), t_ns, signals))
        if self._batch_t0 is None:
            self._batch_t0 = t_ns
        if len(b) >= self.batch_size or t_ns - self._batch_t0 >= self.batch_ns:
            self._push()

    def plant_due(self, t_ns: int) -> bool:
        """Whether a ``log_plant`` at ``t_ns`` would be logged (build the dicts only then)."""
        return self._next_state_ns is None or t_ns >= self._next_state_ns

    def log_plant(self, t_ns: int, inputs: dict, channels: dict, states: dict | None = None,
                  energy: dict | None = None, force: bool = False) -> bool:
        """Plant sample at the profile's ``logging.state_rate`` (other calls are skipped, not
        dropped; returns whether it was logged). Convention (so a logged run is a session):
        ``inputs`` are the commands applied from ``t`` on, ``channels`` the measured outputs
        at ``t`` (before this cycle's step), all SI, keyed by the rig's input/channel names."""
        if not force and self._next_state_ns is not None and t_ns < self._next_state_ns:
            return False
        if self._next_state_ns is None:
            self._next_state_ns = t_ns
        self._next_state_ns += self.state_period_ns
        if self._next_state_ns <= t_ns:                      # fell behind: resync
            self._next_state_ns = t_ns + self.state_period_ns
        rec = {"t": t_ns * 1e-9, "inputs": inputs, "channels": channels}
        if states:
            rec["states"] = states
        self.log("/plant/state", t_ns, rec)
        if energy:
            self.log("/plant/energy", t_ns, {"t": t_ns * 1e-9, **energy})
        return True

    def event(self, t_ns: int, kind: str, **fields) -> None:
        """An event on ``/events``: watchdog, rejected_frame, fault_inserted, mode, ..."""
        self.log("/events", t_ns, {"t": t_ns * 1e-9, "kind": str(kind), **fields})

    def schema(self, topic: str, json_schema: dict) -> None:
        """Give a topic's JSON schema explicitly (before its first record)."""
        self._batch.append({"op": "schema", "topic": topic, "schema": json_schema})

    def flush(self) -> None:
        """Hand the current batch to the writer now (still non-blocking)."""
        self._push()

    # -- internals
    def _lost(self) -> None:
        """The pipe broke: the writer ended (a failed write) or died. Count what was
        waiting as dropped, stop writing, and say why once."""
        self._fd = -1
        self.dropped += self._queued
        self.logged -= self._queued
        self._queued = 0
        self._blobs.clear()
        self._pending.clear()
        if self.failed is None:
            self._child = self._error_line()
            self.failed = self._child.get("error") or "the writer process ended"
            if self.on_failure is not None:
                try:
                    self.on_failure(self.failed)
                except Exception:          # the loop must not die of its report
                    pass

    def _error_line(self, timeout: float = 0.05) -> dict:
        """The writer's last line when its pipe broke, without waiting for it to exit (the
        loop is running): a writer that failed wrote the line before closing its pipe."""
        try:
            fd = self._proc.stdout.fileno()
            if not select.select([fd], [], [], timeout)[0]:
                return {}
            lines = os.read(fd, 1 << 16).decode(errors="replace").strip().splitlines()
            return json.loads(lines[-1]) if lines else {}
        except (ValueError, OSError):
            return {}

    def _read_child(self, timeout: float) -> dict:
        """The writer's last line (its stats, or its error) once it has ended."""
        proc = self._proc
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return {"error": f"the writer process did not end within {timeout:g} s"}
        try:
            lines = proc.stdout.read().decode(errors="replace").strip().splitlines()
            child = json.loads(lines[-1]) if lines else {}
        except (ValueError, OSError):
            child = {}
        if not child and proc.returncode:
            why = (f"signal {signal.Signals(-proc.returncode).name}" if proc.returncode < 0
                   else f"exit code {proc.returncode}")
            child = {"error": f"the writer process died ({why})"}
        return child

    def _send_control(self, item: dict) -> None:
        self._batch.append(item)
        self._push()

    def mirror_to(self, other: "McapLogger") -> None:
        """Offer every batch from now on to ``other`` as well (a second child reading the same
        stream: the live server beside the log writer). The batch is pickled once; each
        child has its own non-blocking buffer, bound and drop count. Attach after both have
        started (each child's ``init`` is its own)."""
        if other is not self and other not in self.mirrors:
            self.mirrors.append(other)

    def _push(self) -> None:
        b = self._batch
        self._batch_t0 = None
        if not b:
            self._drain()
            for m in self.mirrors:
                m._drain()
            return
        self._batch = []
        n = sum(1 for r in b if type(r) is not dict)
        targets = [self, *self.mirrors] if self.mirrors else (self,)
        blob = None
        for t in targets:
            if t._proc is None or t._fd < 0:
                t.dropped += n
                continue
            if len(t._pending) > t.max_pending:
                t.dropped += n
                t._drain()
                continue
            if blob is None:
                blob = pickle.dumps(b, protocol=pickle.HIGHEST_PROTOCOL)
            t._offer(blob, n)

    def _offer(self, blob: bytes, n: int) -> None:
        """Queue one pickled batch of ``n`` records for the child and write what the pipe takes."""
        self._pending += LEN.pack(len(blob))
        self._pending += blob
        self._blobs.append([4 + len(blob), n])
        self._queued += n
        self.logged += n
        if self._queued > self.queued_max:
            self.queued_max = self._queued
        if len(self._pending) > self.pending_max_bytes:
            self.pending_max_bytes = len(self._pending)
        self._drain()

    def _drain(self) -> None:
        if not self._pending or self._fd < 0:
            return
        try:
            n = os.write(self._fd, self._pending)
        except BlockingIOError:
            n = 0
        except OSError:                             # the writer ended: what waits is lost
            self._lost()
            return
        if n:
            del self._pending[:n]
            blobs = self._blobs
            while n and blobs:
                head = blobs[0]
                if head[0] <= n:
                    n -= head[0]
                    self._queued -= head[1]
                    blobs.popleft()
                else:
                    head[0] -= n
                    n = 0


def install_stop_handlers(logger: McapLogger | None = None, on_stop=None) -> None:
    """SIGINT, SIGTERM and SIGHUP finish the file cleanly.

    First signal: call ``on_stop()`` (the bridge sets its stop flag and leaves its loop,
    then closes the logger); without ``on_stop`` raise KeyboardInterrupt in the main thread
    (so ``finally: logger.close()`` runs). A second signal closes the logger at once and
    exits with 128 + signal number.
    """
    state = {"n": 0}

    def handler(signum, frame):
        state["n"] += 1
        if logger is not None:
            logger.stop_requested = True
        if state["n"] == 1:
            if on_stop is not None:
                on_stop()
                return
            raise KeyboardInterrupt
        if logger is not None:
            logger.close()
        os._exit(128 + signum)

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, handler)

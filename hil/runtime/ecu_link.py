"""The side channel between the bench and the reference controller (``hil run --ecu-link
PATH``, ``hil controller --ecu-link PATH``): what an ECU's calibration tool and its
diagnostic read-out are to a real ECU, here for the ECU stand-in only. A real ECU under
test is not on it: its targets and its fault memory are the ECU team's (their XCP or UDS
tool), and the bench runs the same without the link.

Over it the controller

- tells the bench its **targets** once it is up (``hello``): the cycle's set points a test
  or a person may change while the bench runs (forklift: lift target height, bottom
  height, hold time, move speed, stop tolerance; wheel loader: top, bottom, hold), each
  with its value, its SI unit and its bounds from the ``bridge.controller:`` schema
  (hil.config.schema.ControllerSection);
- reports each target change it applied (``applied``: name, value, old, the tick ``k`` it
  applied at) and the **input fault** its detection latched (``fault``: channel, code, t,
  k, phase), so that they are events of the bench's run (``ecu_param``, ``ecu_fault``: the
  MCAP log's ``/events`` and ``/log``, ``--events-file``) and in its summary (``ecu``).

The bench sends a target change (``set``: name, value, ``k``) from its control path
(hil.runtime.control: ``hil ctl set ecu.NAME``, the pytest plugin, the live view's
parameter ``ecu.NAME``) at the cycle boundary before cycle k, before that cycle's sensor
frames leave; the controller applies it at its first tick >= k, before it computes that
tick's command. In lockstep that is exactly tick k.

Transport: Unix datagram sockets, one JSON object per datagram. The bench binds PATH; the
controller binds an abstract address of its own (Linux autobind) and sends ``hello`` to
PATH until it gets there (the two processes start side by side). The bench's send is
non-blocking: the loop never waits for the controller (a full socket refuses the change).
"""

from __future__ import annotations

import json
import os
import socket
import threading
from pathlib import Path

from hil.errors import HilError

MAX_DATAGRAM = 1 << 16


class BenchLink:
    """The bench's end: bound at ``path``; a reader thread takes the controller's datagrams
    and hands them to ``on_event(kind, **fields)`` (the bridge's ``event``, which books an
    event raised outside the loop at the next cycle)."""

    def __init__(self, path: str | os.PathLike, on_event=None):
        self.path = Path(path)
        if self.path.exists() or self.path.is_symlink():
            if not self.path.is_socket():
                raise HilError(f"--ecu-link: {path}: exists and is not a socket")
            self.path.unlink()              # left by a run that died
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        try:
            self.sock.bind(str(self.path))
        except OSError as e:
            self.sock.close()
            raise HilError(f"--ecu-link: {path}: {e.strerror or e}") from None
        self.on_event = on_event
        self.peer = None                    # the controller's address, from its hello
        self.targets: dict[str, dict] = {}  # name -> {value, unit, lo, hi, description}
        self.cycle = None
        self.faults: list[dict] = []
        self.applied: list[dict] = []
        self.sent = 0
        self.refused = 0
        self._closed = False
        self._thread = threading.Thread(target=self._read, name="ecu-link", daemon=True)

    def start(self) -> "BenchLink":
        self._thread.start()
        return self

    @property
    def connected(self) -> bool:
        return self.peer is not None

    def _read(self) -> None:
        while not self._closed:
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except OSError:
                return
            if self._closed:
                return
            try:
                msg = json.loads(data)
            except ValueError:
                continue
            if not isinstance(msg, dict):
                continue
            op = msg.get("op")
            if op == "hello":
                self.peer = addr
                self.cycle = msg.get("cycle")
                self.targets = {str(n): dict(t) for n, t in (msg.get("targets") or {}).items()}
                self._emit("ecu_link", cycle=self.cycle, targets={n: t.get("value") for n, t
                                                                  in self.targets.items()})
            elif op == "applied":
                name = str(msg.get("name"))
                if name in self.targets:
                    self.targets[name]["value"] = msg.get("value")
                rec = {k: msg.get(k) for k in ("name", "value", "old", "k", "for_k", "t")}
                self.applied.append(rec)
                # the event is of the tick it applied at (its k and t are the bench's)
                self._emit("ecu_param", at_k=msg.get("k"), **{k: v for k, v in rec.items()
                                                             if k not in ("k", "t")})
            elif op == "refused":
                self._emit("ecu_refused", at_k=msg.get("k"),
                           **{k: msg.get(k) for k in ("name", "value", "error")})
            elif op == "fault":
                rec = {k: msg.get(k) for k in ("channel", "code", "t", "k", "phase")}
                self.faults.append(rec)
                self._emit("ecu_fault", at_k=msg.get("k"), **{k: v for k, v in rec.items()
                                                             if k not in ("k", "t")})

    def _emit(self, kind: str, **fields) -> None:
        if self.on_event is not None:
            try:
                self.on_event(kind, **fields)
            except Exception:               # the reader must not die of a report
                pass

    def send(self, msg: dict) -> str | None:
        """Send ``msg`` to the controller without waiting; None, or why it could not go."""
        if self.peer is None:
            return "the ECU has not connected to the link (no hello yet)"
        try:
            self.sock.sendto(json.dumps(msg).encode(), socket.MSG_DONTWAIT, self.peer)
        except BlockingIOError:
            self.refused += 1
            return "the ECU's link socket is full"
        except OSError as e:
            self.refused += 1
            return f"the ECU's link: {e.strerror or e}"
        self.sent += 1
        return None

    def summary(self) -> dict:
        return {"link": str(self.path), "connected": self.connected, "cycle": self.cycle,
                "targets": {n: t.get("value") for n, t in self.targets.items()},
                "faults": list(self.faults), "applied": list(self.applied),
                "sent": self.sent, "refused": self.refused}

    def close(self) -> None:
        self._closed = True
        try:                                # wake the reader: one empty datagram
            with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
                s.sendto(b"", str(self.path))
        except OSError:
            pass
        if self._thread.is_alive():
            self._thread.join(1.0)
        self.sock.close()
        try:
            self.path.unlink()
        except OSError:
            pass


class EcuEnd:
    """The controller's end: an autobound abstract address; ``hello`` until the bench's
    socket is there, ``poll`` the bench's requests without waiting, ``send`` reports."""

    def __init__(self, path: str | os.PathLike):
        self.path = str(path)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind("")                  # Linux: an abstract address of its own
        self.sock.setblocking(False)
        self.connected = False

    def hello(self, msg: dict) -> bool:
        """Send the hello; True once it reached the bench's socket."""
        if self.connected:
            return True
        try:
            self.sock.sendto(json.dumps({"op": "hello", **msg}).encode(), self.path)
        except OSError:                     # not bound yet (the bench is starting)
            return False
        self.connected = True
        return True

    def send(self, msg: dict) -> bool:
        try:
            self.sock.sendto(json.dumps(msg).encode(), self.path)
            return True
        except OSError:
            return False

    def poll(self) -> list[dict]:
        out = []
        while True:
            try:
                data = self.sock.recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                return out
            try:
                msg = json.loads(data)
            except ValueError:
                continue
            if isinstance(msg, dict):
                out.append(msg)

    def close(self) -> None:
        self.sock.close()

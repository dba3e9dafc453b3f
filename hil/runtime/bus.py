"""python-can buses opened from configuration, tuned where the OS allows, reopened on failure.

``open_bus`` accepts any python-can interface name (socketcan, udp_multicast, virtual, pcan,
kvaser, ...) with its options. There is no socket code of our own: on the buses whose
python-can object exposes its socket (socketcan: ``bus.socket``; udp_multicast:
``bus._multicast._socket``) we only

- enlarge the receive buffer with ``setsockopt(SOL_SOCKET, SO_RCVBUFFORCE)`` (needs
  CAP_NET_ADMIN; falls back to SO_RCVBUF, capped by net.core.rmem_max), and report the size
  the kernel actually applied (it doubles the request for its bookkeeping);
- read the kernel's drop counter of that socket. The kernel counts frames it discarded
  because the receive queue was full in ``sk_drops``; SO_RXQ_OVFL would deliver it as
  ancillary data of every recvmsg, but python-can's socketcan receive path asks for the
  timestamp only, so the same counter is read with ``getsockopt(SOL_SOCKET, SO_MEMINFO)``
  (entry SK_MEMINFO_DROPS), which works for CAN_RAW and UDP sockets alike.

:class:`ManagedBus` wraps one bus for the real-time loop: a send or receive error marks it
failed, and ``poll`` reopens it with exponential backoff (0.1 s doubling to 5 s) while the
loop keeps running (the plant keeps its state; the watchdog puts it in the safe state).
"""

from __future__ import annotations

import importlib
import inspect
import re
import socket
import struct
import threading
import time
from dataclasses import dataclass, field, replace

import can

from hil.config.schema import BridgeSection
from hil.errors import HilError

SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)
SO_MEMINFO = 55               # linux/sock_diag.h: SK_MEMINFO_VARS u32 values
SK_MEMINFO_DROPS = 8
SK_MEMINFO_VARS = 9

DEFAULTS = {"interface": "udp_multicast", "channel": "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"}


@dataclass
class BusConfig:
    interface: str
    channel: str | None
    options: dict = field(default_factory=dict)
    receive_buffer: int = 4 * 1024 * 1024

    def describe(self) -> str:
        opts = "".join(f" {k}={v}" for k, v in self.options.items())
        return f"{self.interface}:{self.channel}{opts}"


def _parse_value(v: str):
    for conv in (int, float):
        try:
            return conv(v)
        except ValueError:
            pass
    if v.lower() in ("true", "false"):
        return v.lower() == "true"
    return v


def interface_options(interface: str) -> set[str] | None:
    """The keyword options python-can's bus class for ``interface`` takes, or None when it
    cannot say (unknown interface, or a class that reads options from ``**kwargs`` beyond
    the ones it names, as pcan and kvaser do)."""
    try:
        module, cls_name = can.interfaces.BACKENDS[interface]
        cls = getattr(importlib.import_module(module), cls_name)
        src = inspect.getsource(cls.__init__)
    except (KeyError, ImportError, AttributeError, OSError, TypeError):
        return None
    if re.search(r"kwargs\s*(\.get|\.pop|\.update|\[)|in\s+kwargs\b", src):
        return None
    names = set()
    for fn in (cls.__init__, can.BusABC.__init__):
        names |= {n for n, prm in inspect.signature(fn).parameters.items()
                  if n != "self" and prm.kind not in (prm.VAR_KEYWORD, prm.VAR_POSITIONAL)}
    return names


def bus_config(bridge: BridgeSection | dict | None, interface: str | None = None,
               channel: str | None = None, options: list[str] | dict | None = None,
               source: str = "profile") -> BusConfig:
    """Profile ``bridge.bus`` (interface, channel, any python-can option), overridden by
    the command line (``--bus``, ``--channel``, ``--bus-opt K=V``). ``bridge``: the checked
    section (``Profile.bridge``), or a raw mapping checked here."""
    b = bridge if isinstance(bridge, BridgeSection) else BridgeSection.parse(bridge, source)
    spec = dict(b.bus or {})
    prof_iface = spec.pop("interface", None)
    prof_ch = spec.pop("channel", None)
    iface = interface or prof_iface or DEFAULTS["interface"]
    if interface and interface != prof_iface:
        spec, prof_ch = {}, None  # the profile's channel and options belong to its interface
    ch = channel if channel is not None else prof_ch
    if ch is None and iface == DEFAULTS["interface"]:
        ch = DEFAULTS["channel"]
    known = interface_options(iface)
    if known is not None:
        # the profile's options too: a misspelt one would reach python-can's **kwargs, which
        # drops it without a word
        for k in spec:
            if k not in known:
                raise HilError(f"{source}: bridge.bus.{k}: not an option of python-can's "
                               f"'{iface}' interface ({', '.join(sorted(known))})")
    if isinstance(options, dict):
        spec.update(options)
    else:
        for kv in options or []:
            if "=" not in kv:
                raise HilError(f"--bus-opt: {kv}: expected KEY=VALUE")
            k, v = kv.split("=", 1)
            if known is not None and k.strip() not in known:
                raise HilError(f"--bus-opt: {kv}: '{k.strip()}' is not an option of python-can's "
                               f"'{iface}' interface ({', '.join(sorted(known))})")
            spec[k.strip()] = _parse_value(v.strip())
    return BusConfig(str(iface), None if ch is None else str(ch), spec, b.receive_buffer)


def with_fd(cfg: BusConfig, any_fd: bool) -> BusConfig:
    """A contract with CAN FD frames (``any_fd``) opens its bus with ``fd=True`` unless the
    profile or the command line set ``fd`` (kept as given) or the interface is known to take
    no such option: python-can's socketcan opens a classic socket otherwise, and the kernel
    refuses every FD frame on it ("Invalid argument") while vcan0's MTU is 72."""
    if not any_fd or "fd" in cfg.options:
        return cfg
    known = interface_options(cfg.interface)
    if known is not None and "fd" not in known:
        return cfg
    return replace(cfg, options={**cfg.options, "fd": True})


def underlying_socket(bus) -> socket.socket | None:
    """The socket python-can itself opened, where its bus object exposes one."""
    s = getattr(bus, "socket", None)
    if isinstance(s, socket.socket):
        return s
    mc = getattr(bus, "_multicast", None)
    s = getattr(mc, "_socket", None)
    if isinstance(s, socket.socket):
        return s
    return None


def tune_socket(sock: socket.socket | None, nbytes: int) -> dict:
    """Enlarge the receive buffer; report what the kernel applied and whether drops are readable."""
    rep = {"rcvbuf_requested": nbytes, "rcvbuf_bytes": None, "rcvbuf_applied": False,
           "rcvbuf_how": None, "drop_counter": False}
    if sock is None:
        rep["rcvbuf_how"] = "no socket exposed by this interface"
        return rep
    before = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    if nbytes > 0:
        for name, opt in (("SO_RCVBUFFORCE", SO_RCVBUFFORCE), ("SO_RCVBUF", socket.SO_RCVBUF)):
            try:
                sock.setsockopt(socket.SOL_SOCKET, opt, nbytes)
            except OSError as e:
                rep["rcvbuf_how"] = f"{name} refused: {e.strerror}"
                continue
            rep["rcvbuf_how"] = name
            break
    after = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    rep["rcvbuf_bytes"] = after
    rep["rcvbuf_before"] = before
    # the kernel stores twice the request; applied when we got at least what we asked for
    rep["rcvbuf_applied"] = nbytes > 0 and after >= nbytes
    rep["drop_counter"] = kernel_drops(sock) is not None
    return rep


def kernel_drops(sock: socket.socket | None) -> int | None:
    """sk_drops of the socket (frames the kernel discarded for a full receive queue)."""
    if sock is None:
        return None
    try:
        raw = sock.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, 4 * SK_MEMINFO_VARS)
    except OSError:
        return None
    if len(raw) < 4 * (SK_MEMINFO_DROPS + 1):
        return None
    return struct.unpack_from("I", raw, 4 * SK_MEMINFO_DROPS)[0]


def open_bus(cfg: BusConfig) -> tuple[can.BusABC, dict]:
    """Open a python-can bus from ``cfg``; returns (bus, tuning report)."""
    kwargs = dict(cfg.options)
    if cfg.channel is not None:
        kwargs["channel"] = cfg.channel
    try:
        bus = can.Bus(interface=cfg.interface, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError, TypeError) as e:
        raise HilError(f"bus {cfg.describe()}: cannot open: {e}") from None
    rep = tune_socket(underlying_socket(bus), cfg.receive_buffer)
    rep["bus"] = cfg.describe()
    return bus, rep


class ManagedBus:
    """One bus for the loop: never raises from send/recv; reopens with backoff."""

    BACKOFF_MIN = 0.1
    BACKOFF_MAX = 5.0

    def __init__(self, cfg: BusConfig, on_event=None):
        self.cfg = cfg
        self.bus: can.BusABC | None = None
        self.sock = None
        self.report: dict = {}
        self.on_event = on_event or (lambda kind, **kw: None)
        self.failures = 0
        self.reopens = 0
        self.send_errors = 0
        self.recv_errors = 0
        self._backoff = self.BACKOFF_MIN
        self._next_try = 0.0
        self._drops_acc = 0           # drops counted on sockets already closed
        self._drops_at_open = 0       # the current socket's counter when it was opened
        self._lock = threading.Lock() # _fail may be called from the bridge's I/O threads

    def report_events_to(self, fn) -> None:
        """Where the bus's events (``bus_failed``, ``bus_reopened``, ...) go: the bridge
        that drives the bus names itself when it is built (``fn(kind, **fields)``)."""
        self.on_event = fn

    def open(self) -> dict:
        self.bus, self.report = open_bus(self.cfg)
        self.sock = underlying_socket(self.bus)
        self._drops_at_open = kernel_drops(self.sock) or 0
        return self.report

    @property
    def up(self) -> bool:
        return self.bus is not None

    def _fail(self, what: str, err, bus=None) -> None:
        """The bus failed: close it and schedule a reopen. ``bus`` is the bus object the
        failing call used; when another thread has already replaced it, nothing is done
        (the bridge's receive and transmit threads share this object)."""
        with self._lock:
            if bus is not None and bus is not self.bus:
                return
            self.failures += 1
            self._drops_acc += self._current_drops()
            try:
                if self.bus is not None:
                    self.bus.shutdown()
            except Exception:
                pass
            self.bus, self.sock = None, None
            self._next_try = time.monotonic() + self._backoff
        self.on_event("bus_failed", what=what, error=str(err), retry_in_s=self._backoff)

    def poll(self) -> None:
        """Reopen a failed bus when its backoff has run out (cheap when the bus is up)."""
        if self.bus is not None or time.monotonic() < self._next_try:
            return
        try:
            self.bus, self.report = open_bus(self.cfg)
        except HilError as e:
            self._next_try = time.monotonic() + self._backoff
            self._backoff = min(self._backoff * 2, self.BACKOFF_MAX)
            self.on_event("bus_reopen_failed", error=str(e), retry_in_s=self._backoff)
            return
        self.sock = underlying_socket(self.bus)
        self._drops_at_open = kernel_drops(self.sock) or 0
        self.reopens += 1
        self._backoff = self.BACKOFF_MIN
        self.on_event("bus_reopened", bus=self.cfg.describe())

    def recv(self, timeout: float = 0.0):
        bus = self.bus          # one read: another thread may replace it meanwhile
        if bus is None:
            return None
        try:
            return bus.recv(timeout)
        except (can.CanError, OSError, ValueError) as e:
            self.recv_errors += 1
            self._fail("recv", e, bus)
            return None

    def send(self, msg) -> bool:
        bus = self.bus
        if bus is None:
            return False
        try:
            bus.send(msg)
            return True
        except can.CanOperationError as e:
            # a full transmit queue (ENOBUFS) is a lost frame, not a dead bus
            if getattr(e, "error_code", None) == 105:
                self.send_errors += 1
                return False
            self.send_errors += 1
            self._fail("send", e, bus)
            return False
        except (can.CanError, OSError, ValueError) as e:
            self.send_errors += 1
            self._fail("send", e, bus)
            return False

    def _current_drops(self) -> int:
        d = kernel_drops(self.sock)
        return 0 if d is None else d - self._drops_at_open

    def drops(self) -> int | None:
        """Kernel drops on this bus since it was first opened (over reopens), or None."""
        if not self.report.get("drop_counter"):
            return None
        return self._drops_acc + self._current_drops()

    def close(self) -> None:
        if self.bus is not None:
            try:
                self.bus.shutdown()
            except Exception:
                pass
        self.bus = None

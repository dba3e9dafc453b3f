"""The bench's XCP master: pyxcp over a python-can bus (udp_multicast as socketcan), the
variables found by name in the ECU's A2L read with pya2ldb (docs/diagnostics.md, XCP).

:func:`read_a2l` gives each MEASUREMENT and CHARACTERISTIC of an A2L (address, type, unit,
limits); :class:`XcpMaster` connects to the slave on the profile's ``xcp:`` ids, uploads and
downloads a variable by name (a characteristic's value checked against the A2L's limits
before it goes), and measures a set of measurements on a DAQ list of the slave's event 0
(its control tick) with a prescaler, each sample stamped with the slave's timestamp.
pyxcp is configured in code (no configuration file) and runs on the bus it is handed.
Both are optional and heavy (seconds to import on a loaded machine): imported at first use,
so that the plugin and every bench start without them.
"""

from __future__ import annotations

import importlib.util
import logging
import math
import struct
import threading
from dataclasses import dataclass
from pathlib import Path

from hil.errors import HilError

# the xcp extra (pyxcp, pya2ldb): which of them is missing, if one is
XCP_MISSING = next((m for m in ("pyxcp", "pya2l") if importlib.util.find_spec(m) is None), None)

TYPES = {"UBYTE": ("<B", "U8"), "SBYTE": ("<b", "I8"), "UWORD": ("<H", "U16"),
         "SWORD": ("<h", "I16"), "ULONG": ("<I", "U32"), "SLONG": ("<i", "I32"),
         "FLOAT32_IEEE": ("<f", "F32"), "FLOAT64_IEEE": ("<d", "F64")}


@dataclass(frozen=True)
class A2lVariable:
    name: str
    kind: str              # "measurement" | "characteristic"
    address: int
    dtype: str
    unit: str
    lo: float
    hi: float

    @property
    def fmt(self) -> str:
        return TYPES[self.dtype][0]

    @property
    def size(self) -> int:
        return struct.calcsize(self.fmt)


def need_xcp(what: str) -> None:
    if XCP_MISSING is not None:
        raise HilError(f"{what}: {XCP_MISSING} is not installed (pip install "
                       f"'hil-bench-bridge[xcp]')")


def read_a2l(path: str | Path) -> dict[str, A2lVariable]:
    """The measurements and VALUE characteristics of the A2L ``path`` (pya2ldb), by name."""
    need_xcp(str(path))
    import pya2l                                   # heavy, optional: at first use
    from pya2l import model as a2l_model
    path = Path(path)
    if not path.is_file():
        raise HilError(f"{path}: -: no such A2L file")
    logging.getLogger("pya2l").setLevel(logging.ERROR)
    try:
        session = pya2l.import_a2l(str(path), in_memory=True, progress_bar=False,
                                   loglevel="ERROR")
    except Exception as e:
        raise HilError(f"{path}: -: not an A2L pya2ldb reads ({type(e).__name__}: {e})") from None
    out: dict[str, A2lVariable] = {}
    try:
        for m in session.query(a2l_model.Measurement).all():
            if m.datatype not in TYPES or m.ecu_address is None:
                continue
            out[m.name] = A2lVariable(m.name, "measurement", int(m.ecu_address.address),
                                      m.datatype, _unit(m.phys_unit), float(m.lowerLimit),
                                      float(m.upperLimit))
        for c in session.query(a2l_model.Characteristic).all():
            if c.type != "VALUE":
                continue
            rl = session.query(a2l_model.RecordLayout).filter_by(name=c.deposit).first()
            dtype = rl.fnc_values.datatype if rl is not None and rl.fnc_values else None
            if dtype not in TYPES:
                continue
            out[c.name] = A2lVariable(c.name, "characteristic", int(c.address), dtype,
                                      _unit(c.phys_unit), float(c.lowerLimit),
                                      float(c.upperLimit))
    finally:
        session.close()
    if not out:
        raise HilError(f"{path}: -: no MEASUREMENT or CHARACTERISTIC with an address")
    return out


def _unit(pu) -> str:
    return getattr(pu, "unit", None) or ""


def _samples_policy():
    """pyxcp's on-line DAQ policy that keeps every decoded sample as (timestamp ns of the
    slave's clock, values)."""
    from pyxcp.daq_stim import DaqOnlinePolicy      # heavy, optional: at first use

    class Samples(DaqOnlinePolicy):
        def __init__(self):
            super().__init__([], logger=logging.getLogger("hil.xcp"))
            self.pid_off = False    # (pyxcp reads it from its global application otherwise)
            self.rows: list[tuple[int, list]] = []
            self.lock = threading.Lock()

        def initialize(self):
            pass

        def finalize(self):
            pass

        def on_daq_list(self, daq_list, timestamp0, timestamp1, payload):
            with self.lock:
                self.rows.append((int(timestamp1), list(payload)))
    return Samples()


class XcpMaster:
    """pyxcp's Master on ``bus`` (a python-can bus), to the slave on ``cmd_id``/``res_id``,
    with the variables of the A2L ``a2l`` (:func:`read_a2l`)."""

    def __init__(self, bus, cmd_id: int, res_id: int, variables: dict[str, A2lVariable],
                 timeout_s: float = 2.0, where: str = "xcp"):
        need_xcp(where)
        from pyxcp.types import XcpResponseError, XcpTimeoutError   # heavy, optional
        self._errors = (XcpResponseError, XcpTimeoutError)
        self.bus = bus
        self.vars = variables
        self.where = where
        self.cmd_id, self.res_id, self.timeout_s = cmd_id, res_id, timeout_s
        self.master = None
        # pyxcp binds its DAQ policy to the Master it makes: one from the start, its lists
        # given by measure
        self.policy = _samples_policy()
        self.names: list[str] = []
        self.prescaler = 0
        self._open(self.policy)

    def _open(self, policy) -> None:
        from pyxcp.config import create_application_from_config    # heavy, optional
        from pyxcp.master import Master
        app = create_application_from_config(
            {"Transport": {"CAN": {"can_id_master": self.cmd_id, "can_id_slave": self.res_id}}},
            log_level=logging.WARNING)
        app.transport.layer = "CAN"
        app.transport.timeout = self.timeout_s
        app.general.disable_error_handling = True       # an error packet raises at once
        self.master = Master("can", app, policy=policy, transport_layer_interface=self.bus)
        try:
            self.master.transport.connect()        # its listener on the bus
            self.master.connect()
        except self._errors[1]:
            self.master.close()
            raise HilError(f"{self.where}: no answer to CONNECT on 0x{self.cmd_id:X} "
                           f"(slave id 0x{self.res_id:X}) within {self.timeout_s:g} s") from None

    def var(self, name: str, kind: str | None = None) -> A2lVariable:
        v = self.vars.get(name)
        if v is None or (kind is not None and v.kind != kind):
            have = sorted(n for n, x in self.vars.items() if kind is None or x.kind == kind)
            raise HilError(f"{self.where}: {name}: not a {kind or 'variable'} of the A2L "
                           f"(has {', '.join(have)})")
        return v

    def _do(self, what: str, fn, *a):
        try:
            return fn(*a)
        except self._errors[1]:
            raise HilError(f"{self.where}: {what}: no answer within {self.timeout_s:g} s") from None
        except self._errors[0] as e:
            raise HilError(f"{self.where}: {what}: the slave answered {e}") from None

    def upload(self, name: str) -> float:
        """The variable's value now (SHORT_UPLOAD)."""
        v = self.var(name)
        raw = self._do(f"upload {name}", self.master.shortUpload, v.size, v.address, 0)
        return float(struct.unpack(v.fmt, bytes(raw))[0])

    def download(self, name: str, value: float) -> None:
        """Calibrate the characteristic ``name`` (SET_MTA, DOWNLOAD), checked first against
        the A2L's limits; read back by UPLOAD."""
        v = self.var(name, "characteristic")
        value = float(value)
        if not (math.isfinite(value) and v.lo <= value <= v.hi):
            raise HilError(f"{self.where}: download {name}: {value:g} {v.unit} is outside the "
                           f"A2L's limits {v.lo:g} to {v.hi:g}")
        data = struct.pack(v.fmt, value if v.dtype.startswith("FLOAT") else int(round(value)))
        self._do(f"download {name}", self.master.setMta, v.address, 0)
        self._do(f"download {name}", self.master.download, data)
        back = self.upload(name)
        if struct.pack(v.fmt, back if v.dtype.startswith("FLOAT") else int(back)) != data:
            raise HilError(f"{self.where}: download {name}: wrote {value:g}, reads back {back:g}")

    def measure(self, names: list[str], prescaler: int) -> None:
        """Start one DAQ list of ``names`` on event 0 every ``prescaler`` ticks, with
        timestamps. The connection is opened again with the DAQ policy (pyxcp binds the
        policy to its Master)."""
        vs = [self.var(n, "measurement") for n in names]
        if self.names:
            raise HilError(f"{self.where}: measure: a measurement already runs "
                           f"({', '.join(self.names)})")
        if not 1 <= prescaler <= 255:
            raise HilError(f"{self.where}: measure: a prescaler of {prescaler} ticks: the "
                           f"slave's is 1 to 255")
        from pyxcp.daq_stim import DaqList                 # heavy, optional
        policy = self.policy
        policy.daq_lists = [DaqList(
            name="hil", event_num=0, stim=False, enable_timestamps=True,
            measurements=[(v.name, v.address, 0, TYPES[v.dtype][1]) for v in vs],
            priority=0, prescaler=int(prescaler))]
        policy.is_predefined = [False]
        policy.xcp_master = self.master
        self._do("measure: DAQ setup", policy.setup)
        # the payload comes in the order pyxcp packed the ODTs in
        order = [h[0] for h in policy.daq_lists[0].headers]
        self._cols = [order.index(n) for n in names]
        self._do("measure: START_STOP_SYNCH", policy.start)
        self.names, self.prescaler = list(names), int(prescaler)

    def samples(self) -> tuple[list[int], list[list]]:
        """The samples so far: timestamps (ns of the slave's clock) and rows of values in
        the order of ``names``."""
        with self.policy.lock:
            rows = list(self.policy.rows)
        cols = getattr(self, "_cols", [])
        return [r[0] for r in rows], [[r[1][c] for c in cols] for r in rows]

    def close(self) -> None:
        if self.master is None:
            return
        try:
            if self.names:
                try:
                    self.policy.stop()
                except Exception:
                    pass
            try:
                self.master.disconnect()
            except Exception:
                pass
        finally:
            self.master.close()
            listener = getattr(self.master.transport, "listener", None)
            if listener is not None and listener.is_alive():
                listener.join(timeout=1.0)      # before the bus it reads is shut down
            self.master = None

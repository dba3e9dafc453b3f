"""The reference controller's XCP slave (ASAM MCD-1 XCP 1.x on CAN): measurement and
calibration of the variables of hil.ecu.xcp_memory by address, DAQ lists on the control
tick.

XCP on CAN has no header: a command is one frame on the master's id (CTO, up to 8 bytes,
the first the command code), the answer one frame on the slave's id (0xFF positive, 0xFE
and an error code negative); a DAQ list's samples go on the slave's id too, one frame per
ODT, its first byte the ODT's absolute number (PID). MAX_CTO = MAX_DTO = 8.

Served: CONNECT, DISCONNECT, GET_STATUS, GET_COMM_MODE_INFO, GET_ID (ASCII text 0, the A2L's
name 1: by UPLOAD, as a CAN frame holds no more), SET_MTA, UPLOAD, SHORT_UPLOAD, DOWNLOAD,
and dynamic DAQ: FREE_DAQ, ALLOC_DAQ, ALLOC_ODT, ALLOC_ODT_ENTRY, SET_DAQ_PTR, WRITE_DAQ,
SET_DAQ_LIST_MODE, START_STOP_DAQ_LIST, START_STOP_SYNCH, GET_DAQ_PROCESSOR_INFO,
GET_DAQ_RESOLUTION_INFO (what a master needs to lay out its ODTs). One event channel, 0
``tick``: the controller's control tick, every bench cycle (a DAQ list's prescaler divides
it). The timestamp (4 bytes, in the first ODT of a list with the timestamp bit) counts
bench cycles in units of 1 us x the period in us: it is the plant's clock, ``k * period``.
Not served (ERR_CMD_UNKNOWN): block transfer, SET_REQUEST, seed and key (no resource is
protected), STIM, page switching, programming, the predefined/static DAQ commands.

Errors (one frame 0xFE CODE): ERR_CMD_UNKNOWN (0x20) an unserved command, ERR_CMD_SYNTAX
(0x21) a frame too short for its command, ERR_OUT_OF_RANGE (0x22) a size, list, ODT,
entry, event or prescaler outside what the slave has, or a value refused by its limits,
ERR_WRITE_PROTECTED (0x25) a DOWNLOAD into a measurement, ERR_ACCESS_DENIED (0x24) an
address with no memory, ERR_DAQ_CONFIG (0x26) an ODT fuller than a frame, ERR_SEQUENCE
(0x29) the dynamic DAQ commands out of their order (FREE, ALLOC_DAQ, ALLOC_ODT,
ALLOC_ODT_ENTRY), ERR_MEMORY_OVERFLOW (0x30) more lists, ODTs or entries than it holds,
ERR_DAQ_ACTIVE (0x23) a change to a running list. Before CONNECT the slave stays silent
(the standard's rule: a master finds slaves by CONNECT).
"""

from __future__ import annotations

import struct

PID_RES, PID_ERR = 0xFF, 0xFE
ERR_CMD_BUSY, ERR_DAQ_ACTIVE, ERR_CMD_UNKNOWN, ERR_CMD_SYNTAX = 0x10, 0x23, 0x20, 0x21
ERR_OUT_OF_RANGE, ERR_ACCESS_DENIED, ERR_WRITE_PROTECTED = 0x22, 0x24, 0x25
ERR_DAQ_CONFIG, ERR_SEQUENCE, ERR_MEMORY_OVERFLOW = 0x26, 0x29, 0x30
ERR_NAMES = {0x20: "ERR_CMD_UNKNOWN", 0x21: "ERR_CMD_SYNTAX", 0x22: "ERR_OUT_OF_RANGE",
             0x23: "ERR_DAQ_ACTIVE", 0x24: "ERR_ACCESS_DENIED", 0x25: "ERR_WRITE_PROTECTED",
             0x26: "ERR_DAQ_CONFIG", 0x29: "ERR_SEQUENCE", 0x30: "ERR_MEMORY_OVERFLOW"}

CONNECT, DISCONNECT, GET_STATUS, GET_COMM_MODE_INFO, GET_ID = 0xFF, 0xFE, 0xFD, 0xFB, 0xFA
SET_MTA, UPLOAD, SHORT_UPLOAD, DOWNLOAD = 0xF6, 0xF5, 0xF4, 0xF0
SET_DAQ_PTR, WRITE_DAQ, SET_DAQ_LIST_MODE, START_STOP_DAQ_LIST = 0xE2, 0xE1, 0xE0, 0xDE
START_STOP_SYNCH, GET_DAQ_PROCESSOR_INFO, GET_DAQ_RESOLUTION_INFO = 0xDD, 0xDA, 0xD9
FREE_DAQ, ALLOC_DAQ, ALLOC_ODT, ALLOC_ODT_ENTRY = 0xD6, 0xD5, 0xD4, 0xD3

MAX_CTO = MAX_DTO = 8
MAX_DAQ, MAX_ODT_TOTAL, MAX_ENTRIES = 8, 0xFB, 64     # PIDs 0xFC.. are the slave's own
TS_SIZE = 4
# the least length of each served command (its fixed part)
MIN_LEN = {CONNECT: 2, DISCONNECT: 1, GET_STATUS: 1, GET_COMM_MODE_INFO: 1, GET_ID: 2,
           SET_MTA: 8, UPLOAD: 2, SHORT_UPLOAD: 8, DOWNLOAD: 2, SET_DAQ_PTR: 6, WRITE_DAQ: 8,
           SET_DAQ_LIST_MODE: 8, START_STOP_DAQ_LIST: 4, START_STOP_SYNCH: 2,
           GET_DAQ_PROCESSOR_INFO: 1, GET_DAQ_RESOLUTION_INFO: 1, FREE_DAQ: 1, ALLOC_DAQ: 4,
           ALLOC_ODT: 5, ALLOC_ODT_ENTRY: 6}


class _Error(Exception):
    def __init__(self, code: int):
        self.code = code


class _DaqList:
    def __init__(self):
        self.odts: list[list[tuple[int, int]]] = []   # per ODT its entries (address, size)
        self.sizes: list[int] = []                    # entries allocated per ODT
        self.mode = 0
        self.event = 0
        self.prescaler = 1
        self.selected = False
        self.running = False
        self.count = 0
        self.first_pid = 0


class XcpSlave:
    """The protocol engine. ``send(can_id, data)`` puts a frame on the bus; ``memory`` is
    an :class:`hil.ecu.xcp_memory.XcpMemory`; ``period_s`` the control tick's period."""

    def __init__(self, memory, cmd_id: int, res_id: int, send, period_s: float):
        self.mem = memory
        self.cmd_id, self.res_id = cmd_id, res_id
        self._send = send
        self.period_s = period_s
        self.ts_ticks = max(1, int(round(period_s * 1e6)))       # 1 us units per tick
        self.connected = False
        self.mta = 0
        self.daq: list[_DaqList] = []
        self._stage = 0          # dynamic DAQ: 0 freed, 1 lists, 2 ODTs, 3 entries
        self._ptr = None         # (list, odt, entry) of WRITE_DAQ
        self.running = False     # some list runs: the tick samples
        self._live: list[_DaqList] = []
        self.counts = {"commands": 0, "errors": 0, "daq_frames": 0, "daq_lost": 0,
                       "downloads": 0, "ignored": 0}
        self.downloads: list[dict] = []

    # ---- commands -------------------------------------------------------------------
    def on_frame(self, data: bytes) -> None:
        """One frame on the master's id: answer it (or not, before CONNECT)."""
        data = bytes(data)
        if not data:
            return
        if not self.connected and data[0] != CONNECT:
            self.counts["ignored"] += 1
            return
        self.counts["commands"] += 1
        try:
            if len(data) < MIN_LEN.get(data[0], 1):
                raise _Error(ERR_CMD_UNKNOWN if data[0] not in MIN_LEN else ERR_CMD_SYNTAX)
            fn = self._serve.get(data[0])
            if fn is None:
                raise _Error(ERR_CMD_UNKNOWN)
            res = fn(self, data)
        except _Error as e:
            self.counts["errors"] += 1
            self._send(self.res_id, bytes([PID_ERR, e.code]))
            return
        if res is not None:
            self._send(self.res_id, bytes([PID_RES]) + res)

    def _connect(self, d):
        self.connected = True
        # resources CAL/PAG and DAQ; Intel byte order, byte granularity, GET_COMM_MODE_INFO
        return struct.pack("<BBBHBB", 0x05, 0x80, MAX_CTO, MAX_DTO, 1, 1)

    def _disconnect(self, d):
        self._free()
        self.connected = False
        return b""

    def _status(self, d):
        return struct.pack("<BBBH", 0x40 if self.running else 0x00, 0x00, 0x00, 0)

    def _comm_mode_info(self, d):
        # no master block mode, no interleaving; MAX_BS, MIN_ST, QUEUE_SIZE 0; driver 1.0
        return bytes([0, 0x00, 0, 0, 0, 0, 0x10])

    def _get_id(self, d):
        addr, n = self.mem.ids.get(d[1], (0, 0))
        if n:
            self.mta = addr
        # mode 0: the identification is fetched by UPLOAD from the MTA; length 0: none
        return struct.pack("<BHI", 0x00, 0, n)

    def _set_mta(self, d):
        if d[3] != 0:
            raise _Error(ERR_OUT_OF_RANGE)
        (self.mta,) = struct.unpack_from("<I", d, 4)
        return b""

    def _read(self, addr, n):
        if not 1 <= n <= MAX_CTO - 1:
            raise _Error(ERR_OUT_OF_RANGE)
        if not self.mem.readable(addr, n):
            raise _Error(ERR_ACCESS_DENIED)
        self.mem.refresh()
        self.mta = addr + n
        return self.mem.read(addr, n)

    def _upload(self, d):
        return self._read(self.mta, d[1])

    def _short_upload(self, d):
        if d[3] != 0:
            raise _Error(ERR_OUT_OF_RANGE)
        return self._read(struct.unpack_from("<I", d, 4)[0], d[1])

    def _download(self, d):
        n = d[1]
        if not 1 <= n <= MAX_CTO - 2:
            raise _Error(ERR_OUT_OF_RANGE)
        if len(d) < 2 + n:
            raise _Error(ERR_CMD_SYNTAX)
        why = self.mem.write(self.mta, d[2:2 + n])
        if why is not None:
            raise _Error({"access": ERR_ACCESS_DENIED, "protected": ERR_WRITE_PROTECTED,
                          "range": ERR_OUT_OF_RANGE}[why])
        self.downloads.append({"address": self.mta, "data": d[2:2 + n].hex()})
        self.counts["downloads"] += 1
        self.mta += n
        return b""

    # ---- dynamic DAQ ----------------------------------------------------------------
    def _free(self):
        self.daq = []
        self._stage = 0
        self._ptr = None
        self.running = False
        self._live = []

    def _free_daq(self, d):
        self._free()
        return b""

    def _alloc_daq(self, d):
        if self._stage > 1:
            raise _Error(ERR_SEQUENCE)
        (n,) = struct.unpack_from("<H", d, 2)
        if n > MAX_DAQ:
            raise _Error(ERR_MEMORY_OVERFLOW)
        self.daq = [_DaqList() for _ in range(n)]
        self._stage = 1
        return b""

    def _list(self, d, at=2) -> _DaqList:
        (i,) = struct.unpack_from("<H", d, at)
        if i >= len(self.daq):
            raise _Error(ERR_OUT_OF_RANGE)
        return self.daq[i]

    def _alloc_odt(self, d):
        if self._stage not in (1, 2):
            raise _Error(ERR_SEQUENCE)
        dl = self._list(d)
        n = d[4]
        if sum(len(x.odts) for x in self.daq) - len(dl.odts) + n > MAX_ODT_TOTAL:
            raise _Error(ERR_MEMORY_OVERFLOW)
        dl.odts = [[] for _ in range(n)]
        dl.sizes = [0] * n
        pid = 0
        for x in self.daq:
            x.first_pid = pid
            pid += len(x.odts)
        self._stage = 2
        return b""

    def _alloc_odt_entry(self, d):
        if self._stage not in (2, 3):
            raise _Error(ERR_SEQUENCE)
        dl = self._list(d)
        j, n = d[4], d[5]
        if j >= len(dl.odts):
            raise _Error(ERR_OUT_OF_RANGE)
        if n > MAX_ENTRIES:
            raise _Error(ERR_MEMORY_OVERFLOW)
        dl.sizes[j] = n
        dl.odts[j] = []
        self._stage = 3
        return b""

    def _set_daq_ptr(self, d):
        dl = self._list(d)
        j, e = d[4], d[5]
        if j >= len(dl.odts) or e >= dl.sizes[j]:
            raise _Error(ERR_OUT_OF_RANGE)
        if dl.running:
            raise _Error(ERR_DAQ_ACTIVE)
        self._ptr = (dl, j, e)
        return b""

    def _write_daq(self, d):
        if self._ptr is None:
            raise _Error(ERR_SEQUENCE)
        dl, j, e = self._ptr
        size, ext = d[2], d[3]
        (addr,) = struct.unpack_from("<I", d, 4)
        if d[1] != 0xFF or ext != 0 or not 1 <= size <= MAX_DTO - 1:
            raise _Error(ERR_OUT_OF_RANGE)        # no bitwise entries, one extension
        if e >= dl.sizes[j]:
            raise _Error(ERR_OUT_OF_RANGE)
        if not self.mem.readable(addr, size):
            raise _Error(ERR_ACCESS_DENIED)
        entries = dl.odts[j]
        entries[e:e + 1] = [(addr, size)]
        del entries[e + 1:]
        self._ptr = (dl, j, e + 1)
        return b""

    def _set_daq_list_mode(self, d):
        dl = self._list(d)
        mode = d[1]
        (event,) = struct.unpack_from("<H", d, 4)
        prescaler = d[6]
        if mode & 0x22 or event != 0 or prescaler < 1:
            raise _Error(ERR_OUT_OF_RANGE)        # no STIM, no PID_OFF; event 0 only
        if dl.running:
            raise _Error(ERR_DAQ_ACTIVE)
        dl.mode, dl.event, dl.prescaler = mode, event, prescaler
        return b""

    def _check(self, dl: _DaqList):
        for j, entries in enumerate(dl.odts):
            room = MAX_DTO - 1 - (TS_SIZE if j == 0 and dl.mode & 0x10 else 0)
            if sum(n for _, n in entries) > room or len(entries) != dl.sizes[j]:
                raise _Error(ERR_DAQ_CONFIG)

    def _start_stop_daq_list(self, d):
        dl = self._list(d)
        mode = d[1]
        if mode > 2:
            raise _Error(ERR_OUT_OF_RANGE)
        if mode == 0:
            dl.running = dl.selected = False
        else:
            self._check(dl)
            if mode == 1:
                self._start(dl)
            else:
                dl.selected = True
        self._live = [x for x in self.daq if x.running]
        self.running = bool(self._live)
        return bytes([dl.first_pid])

    def _start(self, dl):
        dl.running, dl.selected, dl.count = True, False, 0

    def _start_stop_synch(self, d):
        mode = d[1]
        if mode > 2:
            raise _Error(ERR_OUT_OF_RANGE)
        for dl in self.daq:
            if mode == 0:
                dl.running = dl.selected = False
            elif dl.selected:
                if mode == 1:
                    self._start(dl)
                else:
                    dl.running = dl.selected = False
        self._live = [x for x in self.daq if x.running]
        self.running = bool(self._live)
        return b""

    def _processor_info(self, d):
        # dynamic, prescaler, timestamps; key byte: absolute ODT numbers, extension per
        # entry may differ (only 0 is served), default optimisation
        return struct.pack("<BHHBB", 0x01 | 0x02 | 0x10, MAX_DAQ, 1, 0, 0x00)

    def _resolution_info(self, d):
        # granularity 1 byte, largest entry 7 bytes; no STIM; timestamp 4 bytes, fixed
        # off (a list asks for it), unit 1 us, ticks per timestamp count the period in us
        return struct.pack("<BBBBBH", 1, MAX_DTO - 1, 1, 0, 0x04 | (3 << 4), self.ts_ticks)

    _serve = {CONNECT: _connect, DISCONNECT: _disconnect, GET_STATUS: _status,
              GET_COMM_MODE_INFO: _comm_mode_info, GET_ID: _get_id, SET_MTA: _set_mta,
              UPLOAD: _upload, SHORT_UPLOAD: _short_upload, DOWNLOAD: _download,
              FREE_DAQ: _free_daq, ALLOC_DAQ: _alloc_daq, ALLOC_ODT: _alloc_odt,
              ALLOC_ODT_ENTRY: _alloc_odt_entry, SET_DAQ_PTR: _set_daq_ptr,
              WRITE_DAQ: _write_daq, SET_DAQ_LIST_MODE: _set_daq_list_mode,
              START_STOP_DAQ_LIST: _start_stop_daq_list, START_STOP_SYNCH: _start_stop_synch,
              GET_DAQ_PROCESSOR_INFO: _processor_info,
              GET_DAQ_RESOLUTION_INFO: _resolution_info}

    # ---- the event channel ------------------------------------------------------------
    def tick(self, k: int) -> None:
        """Event 0, the control tick of bench cycle ``k`` (after its command): sample each
        running list its prescaler makes due, one frame per ODT."""
        due = []
        for dl in self._live:
            if dl.count % dl.prescaler == 0:
                due.append(dl)
            dl.count += 1
        if not due:
            return
        mem = self.mem
        mem.refresh()
        ts = struct.pack("<I", k & 0xFFFFFFFF)
        for dl in due:
            for j, entries in enumerate(dl.odts):
                out = bytearray([dl.first_pid + j])
                if j == 0 and dl.mode & 0x10:
                    out += ts
                for addr, n in entries:
                    out += mem.read(addr, n)
                if self._send(self.res_id, bytes(out)):
                    self.counts["daq_frames"] += 1
                else:
                    self.counts["daq_lost"] += 1

    def report(self) -> dict:
        return {"cmd_id": self.cmd_id, "res_id": self.res_id, "connected": self.connected,
                **self.counts, "downloads_applied": list(self.downloads)}

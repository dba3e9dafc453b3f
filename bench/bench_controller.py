"""Benchmark of the reference controller's task (hil.ecu.controller): its CPU per tick with
nothing diagnostic asked, the bus taken out. The controller runs in this process on a bus
of its own that hands it the bench's sensor frames of ``TICKS`` ticks, made beforehand
(each channel at 40 % of its span, as a healthy reading; the tick counting up) and keeps
what it sends; the CPU of its ``run`` over them, per tick frame, best of ``REPEATS``.

- forklift: 1 ms ticks, its UDS server and DTC memory on (diagnostics:), its XCP slave
  (xcp:), no request, no master;
- wheel_loader_j1939: 10 ms ticks; with its diagnostics: its UDS server, DTC memory and
  J1939 DM server (DM1 once a second), no request; a checkout without them runs it bare.

Figures: ``controller_<profile>_cpu_us_per_tick``, ``controller_<profile>_sent`` (frames
the controller sent: the commands, and DM1 once a second where it has one).

``HIL_BENCH_CODE=DIR`` imports ``hil`` from another checkout (the same profiles by name
from its own hil/profiles): the before-and-after of a change, same machine, same script.

Run: ``hil bench --only controller`` (or ``python bench/bench_controller.py``). Never a test.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections import deque
from pathlib import Path

ROOT = Path(os.environ.get("HIL_BENCH_CODE") or Path(__file__).resolve().parent.parent)
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import can  # noqa: E402  (after the path set-up)

from hil.profiles import load_profile  # noqa: E402
from hil.contract.dbc import contract_for, profile_channels  # noqa: E402
from hil.contract.diagnostics import description_of  # noqa: E402
from hil.contract.endpoint import Endpoint  # noqa: E402
from hil.ecu.controller import TARGET_KEYS, Controller, make_cycle  # noqa: E402
from hil.runtime.spec import RunSpec  # noqa: E402

PROFILES = ("forklift", "wheel_loader_j1939")
SECONDS = float(os.environ.get("HIL_BENCH_CONTROLLER_S", "20"))
REPEATS = 7


class FrameBus:
    """What the controller's ManagedBus offers it, over a list of frames: ``recv`` gives
    the next one and, once they are all read, stops the controller."""

    class _Cfg:
        def describe(self):
            return "frames in memory"

    def __init__(self, frames):
        self.frames = deque(frames)
        self.sent = 0
        self.ctl = None
        self.bus = None
        self.cfg = self._Cfg()
        self.report = {}

    def poll(self):
        pass

    def recv(self, timeout=None):
        if self.frames:
            return self.frames.popleft()
        self.ctl.stop_requested = True
        return None

    def send(self, msg):
        self.sent += 1
        return True

    def drops(self):
        return 0


def sensor_frames(contract, channels, period_s: float, seconds: float) -> tuple[list, int]:
    """The bench's sensor frames of ``seconds``, in the order the bridge sends them (the
    tick frame last in its cycle), and the number of tick frames."""
    sensors = sorted(contract.sensors, key=lambda f: bool(f.by_kind("tick")))
    out, ticks = [], 0
    n = int(round(seconds / period_s))
    eps = {f.frame_id: Endpoint(f) for f in sensors}
    for k in range(n):
        for f in sensors:
            every = max(1, int(round(f.cycle_ms / (period_s * 1e3))))
            if k % every:
                continue
            ep = eps[f.frame_id]
            vals = {}
            for s in f.signals:
                if s.kind == "channel":
                    ch = channels[s.ref]
                    x = ch.eng_min + 0.4 * (ch.eng_max - ch.eng_min)
                    form = s.channel_form
                    vals[s.name] = (ch.to_counts(x, period_s) if form == "counts" else
                                    ch.to_volts(x, period_s) if form == "volts" else x)
                elif s.kind == "tick":
                    vals[s.name] = k & int(s.maximum)
                elif s.kind in ("crc", "counter"):
                    continue
                else:
                    vals[s.name] = 0.0 if s.kind != "const" else float(s.ref)
            data = ep.encode_protected(vals) if f.e2e else ep.encode(vals)
            out.append(can.Message(arbitration_id=f.frame_id, data=bytes(data),
                                   is_extended_id=f.extended, is_fd=f.is_fd))
            ticks += bool(f.by_kind("tick"))
    return out, ticks


def one(name: str) -> dict:
    prof = load_profile(name)
    channels = profile_channels(prof)
    contract = contract_for(prof, channels=channels, warn=None)
    cfg = RunSpec.from_profile(prof)
    period = cfg.period_ns * 1e-9
    frames, ticks = sensor_frames(contract, channels, period, SECONDS)
    desc = description_of(prof, channels=tuple(channels or ()), targets=TARGET_KEYS)
    best, sent, diag = None, 0, {}
    for _ in range(REPEATS):
        tick_s = [f.cycle_ms * 1e-3 for f in contract.sensors if f.by_kind("tick")][0]
        cycle = make_cycle(prof, None, period=max(tick_s, period))
        bus = FrameBus(frames)
        ctl = Controller(contract, channels, cycle, bus, period,
                         status=prof.contract.controller if prof.contract is not None else None,
                         source=str(prof.path))
        bus.ctl = ctl
        if desc is not None:
            ctl.enable_diagnostics(desc, prof.diagnostics)
        if getattr(prof, "xcp", None) is not None:          # a checkout with the XCP slave
            ctl.enable_xcp(prof.xcp, f"HIL-REF-CTL {prof.name}")
        cpu0 = time.process_time()
        ctl.run(duration_s=None, linger_s=1e9, wait_first_s=1e9, record_every=0)
        cpu = time.process_time() - cpu0
        best = cpu if best is None else min(best, cpu)
        sent = bus.sent
        diag = {"uds": ctl.uds is not None, "dm": getattr(ctl, "dm", None) is not None,
                "xcp": getattr(ctl, "xcp", None) is not None}
    return {f"controller_{name}_cpu_us_per_tick": round(best / ticks * 1e6, 2),
            f"controller_{name}_sent": sent,
            f"controller_{name}_ticks": ticks,
            f"controller_{name}_diagnostics": "+".join(k for k, v in diag.items() if v) or "none"}


def run() -> dict:
    out = {}
    for name in PROFILES:
        out.update(one(name))
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=1))

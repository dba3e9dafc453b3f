"""What the loop benchmarks share: the bridge started as its own process on a fresh loopback
port, and the forklift ECU side's bus and contract for a peer process."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

from hil.commands.demo import free_udp_port, hil_command
from hil.config.profile import load_profile
from hil.contract.dbc import contract_for, profile_channels
from hil.runtime.bus import ManagedBus, bus_config

ROOT = Path(__file__).resolve().parent.parent

__all__ = ["ROOT", "free_udp_port", "start_bridge", "stop_bridge", "forklift_ecu"]


def start_bridge(port: int, summary: Path, ready: Path, extra=(), timeout_s: float = 180.0):
    """``hil run --profile forklift`` on the udp_multicast ``port``, with its summary and
    ready file; returns the process once the bridge is up (its loop started). Its stderr
    goes to a file beside the summary (``.stderr``), not a pipe: an hour's events would
    fill a pipe nobody reads and block the bridge at its end."""
    ready.unlink(missing_ok=True)
    err = summary.with_suffix(".stderr")
    with open(err, "w") as fh:
        p = subprocess.Popen(hil_command("run", "--profile", "forklift", "--bus", "udp_multicast",
                                         "--bus-opt", f"port={port}", "--summary", str(summary),
                                         "--ready-file", str(ready), *extra),
                             cwd=ROOT, stderr=fh, text=True)
    p.stderr_path = err
    end = time.monotonic() + timeout_s
    while not ready.exists():
        if p.poll() is not None or time.monotonic() > end:
            raise RuntimeError(f"hil run did not start: {err.read_text() if p.poll() is not None else 'timeout'}")
        time.sleep(0.05)
    return p


def stop_bridge(p, timeout_s: float = 120.0) -> str:
    """SIGINT if it still runs (a run with ``--duration`` ends by itself); its stderr."""
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
    p.wait(timeout=timeout_s)
    return p.stderr_path.read_text()


def forklift_ecu(port: int):
    """The ECU side of the forklift contract on ``port``: (channels, contract, open bus)."""
    prof = load_profile("forklift")
    ch = profile_channels(prof)
    c = contract_for(prof, channels=ch, warn=None)
    bus = ManagedBus(bus_config(prof.bridge, options=[f"port={port}"]))
    bus.open()
    return ch, c, bus

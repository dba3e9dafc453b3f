"""What the loop benchmarks share: the bridge started as its own process on a fresh loopback
port, and the forklift ECU side's bus and contract for a peer process."""

from __future__ import annotations

import sys
from pathlib import Path

from hil.profiles import load_profile
from hil.contract.dbc import contract_for, profile_channels
from hil.errors import HilError
from hil.procs import Child, free_udp_port, hil_command
from hil.runtime.bus import ManagedBus, bus_config

ROOT = Path(__file__).resolve().parent.parent

__all__ = ["ROOT", "free_udp_port", "start_bridge", "stop_bridge", "start_peer", "forklift_ecu"]


def start_bridge(port: int, summary: Path, ready: Path, extra=(), timeout_s: float = 180.0) -> Child:
    """``hil run --profile forklift`` on the udp_multicast ``port``, with its summary and
    ready file; returns the supervised process (hil.procs) once the bridge is up (its loop
    started). Its stderr goes to a file beside the summary (``.stderr``), not a pipe: an
    hour's events would fill a pipe nobody reads and block the bridge at its end."""
    ready.unlink(missing_ok=True)
    p = Child("hil run", hil_command("run", "--profile", "forklift", "--bus", "udp_multicast",
                                     "--bus-opt", f"port={port}", "--summary", str(summary),
                                     "--ready-file", str(ready), *extra),
              log=summary.with_suffix(".stderr"), stdout=None, cwd=ROOT).start()
    try:
        p.wait_until(ready.exists, timeout_s, "no ready file")
    except HilError as e:
        p.stop()
        raise RuntimeError(f"hil run did not start: {e}") from None
    return p


def stop_bridge(p: Child, timeout_s: float = 120.0) -> str:
    """SIGINT if it still runs (a run with ``--duration`` ends by itself); its stderr."""
    p.stop(grace_s=timeout_s)
    return p.stderr_text()


def start_peer(name: str, *args, log: Path | None = None) -> Child:
    """A peer process of a benchmark (``python ARGS``: an ECU side, a client), supervised
    like the bridge (hil.procs)."""
    return Child(name, [sys.executable, *map(str, args)], log=log, stdout=None, cwd=ROOT).start()


def forklift_ecu(port: int):
    """The ECU side of the forklift contract on ``port``: (channels, contract, open bus)."""
    prof = load_profile("forklift")
    ch = profile_channels(prof)
    c = contract_for(prof, channels=ch, warn=None)
    bus = ManagedBus(bus_config(prof.bridge, options=[f"port={port}"]))
    bus.open()
    return ch, c, bus

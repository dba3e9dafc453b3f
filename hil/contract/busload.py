"""Bus load of a frame set, with worst-case bit stuffing (classic CAN 2.0).

Bits on the wire of one data frame with ``n`` data bytes, worst case (Davis, Burns, Bril,
Lukkien 2007, "Controller Area Network (CAN) schedulability analysis: refuted, revisited
and revised", eq. 1), interframe space (3 bits) included:

- standard (11-bit) id:  g = 34 stuffable bits -> C = 8n + 47 + floor((34 + 8n - 1) / 4)
- extended (29-bit) id:  g = 54 stuffable bits -> C = 8n + 67 + floor((54 + 8n - 1) / 4)

(47 = 1 SOF + 11 id + 1 RTR + 1 IDE + 1 r0 + 4 DLC + 15 CRC + 1 CRC delimiter + 1 ACK +
1 ACK delimiter + 7 EOF + 3 IFS; only SOF..CRC, 34 + 8n bits, are subject to stuffing, and
at worst every 4 bits after the first 5 add a stuff bit.) An 8-byte standard frame is 135
bits; a 1 Mbit/s bus carries at most 7407 of them per second.

CAN FD (ISO 11898-1:2015) frames are counted in two phases. Arbitration at the nominal bit
rate: SOF, the id (11, or 29 with SRR and IDE), RRS/IDE, FDF, res, BRS, worst-case
dynamic stuffing over those (one stuff bit per 4 after the first) and, after the CRC field,
CRC delimiter, ACK, ACK delimiter, EOF and IFS (1 + 1 + 1 + 7 + 3 = 13 bits). The data phase,
at the data bit rate with the bit-rate switch (else nominal): ESI, DLC (4), the data (8n
for the FD length n, 0..64), dynamic stuffing up to the CRC field, the stuff count (4 bits
with its parity) and the CRC (17 bits up to 16 data bytes, 21 above) with the fixed stuff
bits (one per 4 bits of stuff count and CRC, plus one before). ``frame_time_fd`` gives
the worst-case time of one frame; dividing by the nominal bit rate expresses it as
nominal bits for the load.

Load = sum over frames of C_i / T_i, divided by the bitrate. Above 50 % the bridge warns;
above 80 % it refuses (arbitration latency of the low-priority frames grows without bound
as the load approaches 100 %).
"""

from __future__ import annotations

from dataclasses import dataclass

from hil.errors import HilError

WARN_LOAD = 0.50
REFUSE_LOAD = 0.80


def frame_bits(dlc: int, extended: bool = False) -> int:
    """Worst-case bits of one classic CAN data frame with ``dlc`` bytes (IFS included)."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN DLC must be 0..8, got {dlc}")
    if extended:
        return 8 * dlc + 67 + (54 + 8 * dlc - 1) // 4
    return 8 * dlc + 47 + (34 + 8 * dlc - 1) // 4


@dataclass
class BusLoad:
    bitrate: int
    bits_per_s: float
    frames_per_s: float
    rows: list[dict]

    @property
    def load(self) -> float:
        return self.bits_per_s / self.bitrate

    @property
    def verdict(self) -> str:
        if self.load > REFUSE_LOAD:
            return "refuse"
        if self.load > WARN_LOAD:
            return "warn"
        return "ok"

    def summary(self) -> str:
        return (f"bus load {100 * self.load:.1f} % of {self.bitrate / 1e3:g} kbit/s "
                f"({self.frames_per_s:.0f} frames/s, {self.bits_per_s / 1e3:.1f} kbit/s worst case)")


FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def frame_time_fd(n: int, extended: bool, bitrate: int, data_bitrate: int | None) -> float:
    """Worst-case seconds of one CAN FD data frame with ``n`` bytes (IFS included)."""
    if n not in FD_LENGTHS:
        raise ValueError(f"CAN FD length must be one of {FD_LENGTHS}, got {n}")
    arb = 1 + (32 if extended else 12) + 3           # SOF, id (+SRR, IDE), RRS/IDE, FDF, res
    brs = 1
    data = 1 + 4 + 8 * n                             # ESI, DLC, data
    dyn = arb + brs + data
    stuff_dyn = (dyn - 1) // 4                       # worst case over SOF .. end of data
    crc = 17 if n <= 16 else 21
    fixed = 4 + crc                                  # stuff count + parity, CRC
    fixed_stuff = 1 + (fixed + 3) // 4               # one stuff bit before, one per 4 bits
    # the stuff bits of the arbitration part are at the nominal rate, the rest at the data rate
    arb_bits = arb + brs + (arb + brs - 1) // 4
    data_bits = data + (stuff_dyn - (arb + brs - 1) // 4) + fixed + fixed_stuff
    tail = 13                                        # CRC delim, ACK, ACK delim, EOF, IFS
    dr = data_bitrate or bitrate
    return (arb_bits + tail) / bitrate + data_bits / dr


def bus_load(frames, bitrate: int, data_bitrate: int | None = None) -> BusLoad:
    """``frames``: iterable of (name, dlc, extended, cycle_s[, is_fd]); an FD frame's
    data phase runs at ``data_bitrate`` (None: the nominal rate, no bit-rate switch)."""
    if not bitrate or bitrate <= 0:
        raise ValueError(f"bitrate must be > 0, got {bitrate}")
    rows, total, fps = [], 0.0, 0.0
    for row in frames:
        name, dlc, extended, cycle_s = row[:4]
        fd = len(row) > 4 and bool(row[4])
        if not cycle_s or cycle_s <= 0:
            raise ValueError(f"{name}: cycle time must be > 0")
        bits = (frame_time_fd(dlc, extended, bitrate, data_bitrate) * bitrate if fd
                else frame_bits(dlc, extended))
        rate = 1.0 / cycle_s
        rows.append({"frame": name, "dlc": dlc, "bits": round(bits, 2), "fd": fd, "per_s": rate, "bits_per_s": bits * rate})
        total += bits * rate
        fps += rate
    return BusLoad(bitrate=int(bitrate), bits_per_s=total, frames_per_s=fps, rows=rows)


def check_bus_load(load: BusLoad, where: str, warn=print) -> BusLoad:
    """Warn above 50 %, raise HilError above 80 %."""
    if load.verdict == "refuse":
        raise HilError(f"{where}: bridge.bitrate: {load.summary()} is above the "
                       f"{100 * REFUSE_LOAD:.0f} % limit; raise the bitrate or slow the frames")
    if load.verdict == "warn" and warn is not None:
        warn(f"hil: warning: {where}: {load.summary()} is above {100 * WARN_LOAD:.0f} %")
    return load

#!/usr/bin/env python3
"""Two-process python-can smoke test over a real SocketCAN interface (vcan0).

    python tests/vcan/smoke_vcan.py [--channel vcan0] [--frames 1000]

What it checks (exit status 0 only if all hold):

* A *sender* process (this script again, ``--role send``) sends ``--frames`` frames as fast as
  python-can lets it, each carrying its sequence number; this *receiver* process gets every one
  of them, in order (frames sent == frames received).
* The receiver's python-can socket had its receive buffer enlarged with ``SO_RCVBUFFORCE``
  (raw CAN sockets have no flow control: with the default ~212 KB a receiver that the slow
  guest deschedules loses frames), and the kernel's drop counter of
  that socket is 0.
* The drop counter itself is real: a second, *probe* socket on the same bus is given the
  smallest receive buffer the kernel allows and is not read until the burst is over. It must
  drop frames, and its kernel drop counter, read two ways, must account for them exactly:
  ``SO_RXQ_OVFL`` (the counter the kernel attaches to each received frame as ancillary data)
  and ``SO_MEMINFO`` (``sk_drops``, the same counter, read with getsockopt), with
  ``probe received + probe dropped == sent``.

Why two ways: python-can's receive path (``capture_message``) accepts exactly one ancillary
item (the timestamp) and asserts otherwise, so ``SO_RXQ_OVFL`` must not be switched on on
python-can's own socket: the first drop would then crash its ``recv``. ``SO_MEMINFO`` reads the
same counter without touching the receive path, so that is what the receiver uses on
python-can's socket; the probe shows that the two agree.

The last line printed is ``VCAN_SMOKE_RESULT {json}`` with the counts.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import select
import socket
import struct
import subprocess
import sys
import time

import can

# Socket options (linux/asm-generic/socket.h, linux/sock_diag.h); Python's socket module does
# not name all of them.
SO_RCVBUFFORCE = 33
SO_RXQ_OVFL = 40
SO_MEMINFO = 55
SK_MEMINFO_VARS = 9  # u32 fields: rmem_alloc, rcvbuf, wmem_alloc, sndbuf, fwd_alloc, ...
SK_MEMINFO_DROPS = 8  # ... wmem_queued, optmem, backlog, drops

FRAME_ID = 0x1F0
MARKER = 0xFFFFFFFF  # sequence number of the one frame sent after the burst (see receive())
RCVBUF_BYTES = 8 * 1024 * 1024  # 1000 classic frames need ~1 MB of skb memory; 8 MiB is ample
CAN_FRAME = struct.Struct("=IB3x8s")  # struct can_frame: can_id, len, pad, data[8]


def set_rcvbuf(sock: socket.socket, nbytes: int) -> int:
    """Enlarge (or shrink) a socket's receive buffer; return what the kernel granted.

    SO_RCVBUFFORCE (root / CAP_NET_ADMIN) ignores net.core.rmem_max; without the privilege
    fall back to SO_RCVBUF, which the kernel caps at rmem_max. The kernel doubles the value
    for its bookkeeping, and getsockopt returns the doubled figure.
    """
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, nbytes)
    except PermissionError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, nbytes)
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def socket_drops(sock: socket.socket) -> int:
    """The kernel's count of frames dropped at this socket (sk_drops), via SO_MEMINFO."""
    raw = sock.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, 4 * SK_MEMINFO_VARS)
    return struct.unpack(f"={len(raw) // 4}I", raw)[SK_MEMINFO_DROPS]


def open_probe(channel: str) -> socket.socket:
    """A raw CAN socket with the smallest receive buffer and SO_RXQ_OVFL switched on."""
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    s.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 0)  # the kernel raises it to its minimum
    s.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER,
                 struct.pack("=II", FRAME_ID, socket.CAN_SFF_MASK))
    s.bind((channel,))
    return s


def read_probe(s: socket.socket, timeout: float | None) -> tuple[bytes, int] | None:
    """One frame from the probe: (data, SO_RXQ_OVFL value or 0), or None if none came in time.

    The kernel attaches the SO_RXQ_OVFL cmsg (a u32: the socket's drop count at the moment the
    frame was queued) only once that count is non-zero, so a missing cmsg means 0.
    """
    s.settimeout(timeout)
    try:
        raw, anc, _flags, _addr = s.recvmsg(CAN_FRAME.size, socket.CMSG_SPACE(4))
    except (BlockingIOError, socket.timeout):
        return None
    ovfl = 0
    for level, ctype, cdata in anc:
        if level == socket.SOL_SOCKET and ctype == SO_RXQ_OVFL:
            ovfl = struct.unpack("=I", cdata[:4])[0]
    return CAN_FRAME.unpack(raw)[2], ovfl


def send(channel: str, frames: int) -> int:
    """Sender role: send frames 0..frames-1 (u32 sequence number, little endian) and exit."""
    retries = 0
    give_up = time.monotonic() + 60.0  # a bound on the whole burst, whatever the kernel does
    with can.Bus(interface="socketcan", channel=channel) as bus:
        for seq in range(frames):
            msg = can.Message(arbitration_id=FRAME_ID, is_extended_id=False,
                              data=struct.pack("<I4x", seq))
            while True:
                try:
                    bus.send(msg, timeout=1.0)
                    break
                except can.CanOperationError:  # ENOBUFS: the tx queue is full; wait and retry
                    retries += 1
                    if time.monotonic() > give_up:
                        print(json.dumps({"sent": seq, "send_retries": retries}), flush=True)
                        return 1
                    time.sleep(0.001)
    print(json.dumps({"sent": frames, "send_retries": retries}), flush=True)
    return 0


def progress(msg: str) -> None:
    print(f"smoke_vcan: [{time.monotonic():.2f}] {msg}", file=sys.stderr, flush=True)


def receive(channel: str, frames: int, timeout_s: float) -> int:
    """Receiver role: open the sockets, start the sender, check what arrives."""
    t0 = time.monotonic()
    probe = open_probe(channel)
    probe_rcvbuf = probe.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    with can.Bus(interface="socketcan", channel=channel,
                 can_filters=[{"can_id": FRAME_ID, "can_mask": 0x7FF}]) as bus:
        rcvbuf = set_rcvbuf(bus.socket, RCVBUF_BYTES)
        # Both sockets are bound before the sender starts, so no frame can pass unseen.
        sender = subprocess.Popen(
            [sys.executable, os.path.abspath(__file__), "--role", "send",
             "--channel", channel, "--frames", str(frames)],
            stdout=subprocess.PIPE, text=True)
        t_send = time.monotonic()
        progress(f"sockets bound (rcvbuf {rcvbuf} B), sender started")
        got: list[int] = []
        deadline = t_send + timeout_s
        while len(got) < frames and time.monotonic() < deadline:
            msg = bus.recv(timeout=0.5)
            if msg is None:
                if sender.poll() is not None and not select.select([bus.socket], [], [], 0.5)[0]:
                    break  # the sender is done and nothing more is queued
                continue
            got.append(struct.unpack_from("<I", msg.data)[0])
        t_done = time.monotonic()
        progress(f"received {len(got)} of {frames} frames")
        try:
            out, _ = sender.communicate(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            sender.kill()
            out, _ = sender.communicate()
        sender_report = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
        progress(f"sender exited {sender.returncode}: {out.strip()}")
        drops = socket_drops(bus.socket)
        # The probe: read what it kept of the burst, then have one marker frame queued on it
        # after the drops happened; its SO_RXQ_OVFL cmsg carries the probe's drop count.
        probe_read = 0
        while read_probe(probe, 0.0) is not None:
            probe_read += 1
        bus.send(can.Message(arbitration_id=FRAME_ID, is_extended_id=False,
                             data=struct.pack("<I4x", MARKER)))
        probe_ovfl = None
        while (r := read_probe(probe, 5.0)) is not None:
            if struct.unpack_from("<I", r[0])[0] == MARKER:
                probe_ovfl = r[1]
                break
        progress(f"probe: read {probe_read} of the burst, marker {'seen' if probe_ovfl is not None else 'NOT seen'}")
    probe_meminfo = socket_drops(probe)
    probe.close()

    in_order = got == list(range(len(got)))
    result = {
        "channel": channel,
        "kernel": platform.release(),
        "frames_sent": sender_report.get("sent", 0),
        "frames_received": len(got),
        "in_order": in_order,
        "kernel_drops": drops,
        "rcvbuf_bytes": rcvbuf,
        "send_retries": sender_report.get("send_retries"),
        "sender_rc": sender.returncode,
        "probe_rcvbuf_bytes": probe_rcvbuf,
        "probe_received": probe_read,
        "probe_drops_rxq_ovfl": probe_ovfl,
        "probe_drops_meminfo": probe_meminfo,
        "burst_s": round(t_done - t_send, 3),
        "wall_s": round(time.monotonic() - t0, 3),
    }
    problems = []
    if sender.returncode != 0:
        problems.append(f"sender exited {sender.returncode}")
    if result["frames_sent"] != frames:
        problems.append(f"sender reports {result['frames_sent']} of {frames} frames sent")
    if len(got) != frames:
        problems.append(f"received {len(got)} of {frames} frames")
    if not in_order:
        problems.append("frames out of order")
    if drops != 0:
        problems.append(f"python-can socket dropped {drops} frames (SO_MEMINFO)")
    if probe_meminfo == 0:
        problems.append("the probe socket dropped nothing: its drop counter was not exercised")
    if probe_ovfl is None:
        problems.append("the probe never got the marker frame sent after the burst")
    elif probe_ovfl != probe_meminfo:
        problems.append(f"probe drops disagree: SO_RXQ_OVFL {probe_ovfl} vs SO_MEMINFO {probe_meminfo}")
    if probe_read + probe_meminfo != result["frames_sent"]:
        problems.append(f"probe read {probe_read} + dropped {probe_meminfo} != sent {result['frames_sent']}")
    result["passed"] = not problems
    result["problems"] = problems
    print("VCAN_SMOKE_RESULT " + json.dumps(result, sort_keys=True), flush=True)
    return 0 if not problems else 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for the frames")
    ap.add_argument("--role", choices=["receive", "send"], default="receive")
    a = ap.parse_args(argv)
    if not os.path.exists(f"/sys/class/net/{a.channel}"):
        print(f"smoke_vcan: no interface {a.channel} (/sys/class/net/{a.channel} is absent)",
              file=sys.stderr)
        return 2
    if a.role == "send":
        return send(a.channel, a.frames)
    return receive(a.channel, a.frames, a.timeout)


if __name__ == "__main__":
    sys.exit(main())

"""``hil ctl --socket PATH OP ...``: one request to a running bridge's control socket
(hil.runtime.control, ``hil run --control PATH``), its acknowledgement as JSON on stdout."""

from __future__ import annotations

import json

from hil.errors import HilError
from hil.io.stimulus_table import read_table
from hil.runtime.control import ControlClient, ControlSocketError


def cmd_ctl(args) -> int:
    """``hil ctl --socket PATH OP ...``: one request, its acknowledgement as JSON on stdout;
    a refused request is one line ``hil: ctl OP: PROBLEM``, exit 2."""
    op = args.op.replace("-", "_")
    msg: dict = {"op": op}
    if op == "fault":
        msg.update(channel=args.channel, kind=args.kind)
        if args.value is not None:
            msg["value"] = args.value
    elif op == "clear":
        msg.update(channel=args.channel, kind=args.kind)
    elif op == "set":
        msg.update(name=args.name, value=args.value)
    elif op == "force":
        msg.update(input=args.input, value=args.value)
    elif op == "release":
        msg["input"] = args.input
    elif op == "pause_link":
        msg["seconds"] = args.seconds
    elif op == "net_fault":
        msg.update(frame=None if args.frame in (None, "-", "*") else args.frame, kind=args.kind)
        for key in ("value", "count", "seconds", "seed"):
            if getattr(args, key, None) is not None:
                msg[key] = getattr(args, key)
    elif op == "net_clear":
        msg.update(frame=args.frame, kind=args.kind)
    elif op == "restbus":
        msg.update(node=args.node, on=args.state == "on")
    elif op == "stimulus":
        msg.update(target=args.target, kind=args.kind)
        for kv in args.args:
            key, sep, val = kv.partition("=")
            if not sep:
                raise HilError(f"ctl stimulus: {kv!r}: give KEY=VALUE (from=0 to=100 seconds=2)")
            msg[key] = val.split(",") if "," in val else val
        if "file" in msg:                # a table from a CSV, read here, not in the loop
            msg["t"], msg["v"] = read_table(msg.pop("file"), "ctl stimulus")
    elif op == "stimulus_stop":
        msg["target"] = args.target
    elif op == "read":
        msg["names"] = args.names or None
    elif op == "advance":
        msg["seconds"] = args.seconds
    try:
        with ControlClient(args.socket, timeout=args.timeout) as c:
            ack = c.request(msg)
    except ControlSocketError as e:     # worded with the flag that named the socket
        hint = " (is a run serving this control socket?)"
        why = e.problem.replace(hint, f" (is `hil run --control {e.path}` running?)")
        raise HilError(f"--socket: {e.path}: {why}") from None
    if not ack.get("ok"):
        raise HilError(f"ctl: {ack.get('error')}")
    print(json.dumps(ack))
    return 0

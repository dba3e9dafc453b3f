"""``hil ctl --socket PATH OP ...``: one request to a running bridge's control socket
(hil.runtime.control, ``hil run --control PATH``), its acknowledgement as JSON on stdout."""

from __future__ import annotations

import json

from hil.errors import HilError
from hil.runtime.control import ControlClient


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
    elif op == "read":
        msg["names"] = args.names or None
    elif op == "advance":
        msg["seconds"] = args.seconds
    with ControlClient(args.socket, timeout=args.timeout) as c:
        ack = c.request(msg)
    if not ack.get("ok"):
        raise HilError(f"ctl: {ack.get('error')}")
    print(json.dumps(ack))
    return 0

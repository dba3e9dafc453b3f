"""``hil replay SESSION --profile P (--to-bus | --to-plant)``.

--to-plant: the session (CSV + sidecar, our MCAP, or a CAN trace) drives the plant in fast
mode with its conditions; writes DIR/replay.json, DIR/replay.md and a PNG per channel
(hil.analysis.replay).
--to-bus: the recorded sensor frames (MCAP ``/can/tx``, or a trace's sensor frames) go onto
the bus (``--bus/--channel``, default the profile's ``bridge.bus``) with the recorded timing,
scaled by ``--speed`` (hil.runtime.player).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from hil.analysis.replay import replay_to_plant
from hil.profiles import load_profile
from hil.io.sessions import load_session
from hil.runtime.bus import bus_config, open_bus
from hil.runtime.player import play, recorded_frames


def cmd_replay(args) -> int:
    prof = load_profile(args.profile)
    if args.to_plant:
        return _to_plant(args, prof)
    return _to_bus(args, prof)


def _to_plant(args, prof) -> int:
    print(f"replay: loading {args.session}", file=sys.stderr, flush=True)
    sess = load_session(args.session, prof)
    if sess.meta.get("recovery"):
        print(f"hil: warning: {args.session}: {sess.meta['recovery']}", file=sys.stderr)
    print(f"replay: {len(sess.t)} samples, {sess.duration:.3f} s, channels "
          f"{', '.join(sess.measurements)}; conditions {sess.conditions or 'none'}",
          file=sys.stderr, flush=True)
    res = replay_to_plant(sess, prof, out_dir=args.out)
    for c, m in res.metrics.items():
        print(f"  {c:8s} fit {m['fit_pct']:8.3f} %  mae {m['mae']:.4g} {res.units.get(c, '')}  "
              f"mean_rel {m['mean_rel']:.4g}  k_ps {m['k_ps']:.5f}")
    for f in res.faults:
        print(f"  fault {f['channel']} {f['code']} {f['t_start']:.3f}..{f['t_end']:.3f} s "
              f"({f.get('samples_excluded', 0)} samples left out)")
    print(f"replay: {res.rtf:.0f}x real time; wrote {Path(args.out) / 'replay.json'}, replay.md, "
          f"{len(res.metrics)} plots", file=sys.stderr)
    return 0


def _to_bus(args, prof) -> int:
    frames = recorded_frames(args.session, prof)
    cfg = bus_config(prof.bridge, args.bus, args.channel, getattr(args, "bus_opt", None), str(prof.path))
    bus, _ = open_bus(cfg)
    dur = (frames[-1].timestamp - frames[0].timestamp) / args.speed
    print(f"replay: {len(frames)} sensor frames, {dur:.3f} s at speed {args.speed:g} onto "
          f"{cfg.describe()}", file=sys.stderr, flush=True)
    try:
        st = play(frames, bus, speed=args.speed,
                  progress=lambda i, n: print(f"  {i}/{n} frames", file=sys.stderr, flush=True))
    finally:
        bus.shutdown()
    print(json.dumps(st))
    return 0 if st["send_errors"] == 0 else 1

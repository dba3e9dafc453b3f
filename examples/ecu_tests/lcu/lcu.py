"""LCU, a lift control unit written for its own contract (lcu.dbc), in plain Python with
python-can and cantools: the ECU under test of test_lcu.py and lcu_open_wire.hil.yaml.

It knows nothing of the bench but the bus and its DBC. It runs on the rig's sensor frame
(RIG_Sensors, every 10 ms, its tick counting the rig's 1 ms cycles):

- reads the draw-wire encoder's and the pressure transmitter's output voltages (0-10 V:
  0-2900 mm of fork over the encoder's 2:1 pulley, 0-600 bar) and checks each for an open
  wire (below -0.5 V; the input's bias pulls an open wire to -1 V) on two frames in a row;
- every 20 ms: lifts the fork to ``--target`` (a P loop on the position to a pump speed
  command, its rate limited), holds it ``--hold`` seconds with the valve closed, lowers it to
  ``--bottom``; sends LCU_LiftCmd under AUTOSAR E2E profile 5 (data id 0x0A51);
- every 50 ms LCU_Status (page 0 its position and target, page 1 its pressure and position
  error, in turn), every 100 ms LCU_Diag (its active DTC).

On an open wire it sets its DTC (ForkPosOpenWire / CylPressOpenWire), commands zero speed
with the valve closed and stays there (LcuState Fault). ``--no-open-wire-detection`` turns
the detection off (the ECU then steers on the open-wire voltage).

    python lcu.py --interface udp_multicast --channel GROUP --port PORT [--target 0.3]
"""

import argparse
import signal
import sys
from pathlib import Path

import can
import cantools
from cantools.autosar.end_to_end import compute_profile5_crc

DATA_ID = 0x0A51
OPEN_WIRE_V = -0.5          # below: an open wire (the bias level is -1 V)
X_PER_V = 2.9 / 10.0        # m per V: 0..1450 mm of wire over a 2:1 pulley
BAR_PER_V = 600.0 / 10.0
RPM_MAX = 3000.0
RPM_MIN = 300.0
RPM_STEP = 120.0            # rate limit per 20 ms step (3000 rpm in 0.5 s)
KP = 60000.0                # rpm per m of position error (3000 rpm at 50 mm)
TOL = 0.005                 # m
IDLE, LIFT, HOLD, LOWER, DONE, FAULT = 0, 1, 2, 3, 4, 15
DTC_POS, DTC_PRESS = 0xC10113, 0xC10213


class Lcu:
    def __init__(self, target, hold, bottom, idle, detect):
        self.target, self.hold, self.bottom, self.idle = target, hold, bottom, idle
        self.detect = detect
        self.state, self.t_state = IDLE, 0.0
        self.rpm, self.valve = 0.0, 0
        self.x = self.p = 0.0
        self.bad = {"x": 0, "p": 0}
        self.dtc, self.n_dtc = 0, 0

    def sense(self, v_x, v_p):
        """One sensor frame: the voltages, the open-wire check."""
        self.x, self.p = v_x * X_PER_V, v_p * BAR_PER_V
        for key, v, dtc in (("x", v_x, DTC_POS), ("p", v_p, DTC_PRESS)):
            self.bad[key] = self.bad[key] + 1 if v < OPEN_WIRE_V else 0
            if self.detect and self.bad[key] >= 2 and self.state != FAULT:
                self.dtc, self.n_dtc = dtc, self.n_dtc + 1
                self.state = FAULT

    def _toward(self, rpm):
        self.rpm = max(self.rpm - RPM_STEP, min(self.rpm + RPM_STEP, rpm))

    def step(self, t):
        """The 20 ms control step at time t [s]."""
        if self.state == IDLE and t >= self.idle:
            self.state, self.t_state = LIFT, t
        if self.state == LIFT:
            e = self.target - self.x
            if e <= TOL:
                self.state, self.t_state = HOLD, t
            else:
                self.valve = 1
                self._toward(min(RPM_MAX, max(RPM_MIN, KP * e)))
        if self.state == HOLD:
            self.rpm, self.valve = 0.0, 0
            if t - self.t_state >= self.hold:
                self.state, self.t_state = LOWER, t
        if self.state == LOWER:
            e = self.x - self.bottom
            if e <= TOL:
                self.state, self.rpm, self.valve = DONE, 0.0, 0
            else:
                self.valve = 1
                self._toward(-min(RPM_MAX, max(RPM_MIN, KP * e)))
        if self.state in (DONE, FAULT, IDLE):
            self.rpm, self.valve = 0.0, 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--interface", default="udp_multicast")
    ap.add_argument("--channel", required=True)
    ap.add_argument("--port", type=int, default=None, help="udp_multicast's port")
    ap.add_argument("--dbc", default=str(Path(__file__).with_name("lcu.dbc")))
    ap.add_argument("--target", type=float, default=0.3, help="fork height [m]")
    ap.add_argument("--hold", type=float, default=0.5, help="hold time [s]")
    ap.add_argument("--bottom", type=float, default=0.02, help="lowered height [m]")
    ap.add_argument("--idle", type=float, default=0.2, help="wait before the lift [s]")
    ap.add_argument("--no-open-wire-detection", action="store_true")
    ap.add_argument("--data-id", type=lambda v: int(v, 0), default=DATA_ID,
                    help="its command's E2E data id (default 0x0A51, the contract's)")
    a = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))

    db = cantools.database.load_file(a.dbc)
    sens, cmd = db.get_message_by_name("RIG_Sensors"), db.get_message_by_name("LCU_LiftCmd")
    stat, diag = db.get_message_by_name("LCU_Status"), db.get_message_by_name("LCU_Diag")
    opts = {"port": a.port} if a.port is not None else {}
    bus = can.Bus(interface=a.interface, channel=a.channel, **opts)
    lcu = Lcu(a.target, a.hold, a.bottom, a.idle, not a.no_open_wire_detection)
    print(f"lcu: on {a.interface} {a.channel}{f' port {a.port}' if a.port else ''}, target "
          f"{a.target} m, open-wire detection {'on' if lcu.detect else 'off'}",
          file=sys.stderr, flush=True)
    counter, page, last, base = 0, 0, None, 0
    try:
        while True:
            msg = bus.recv(1.0)
            if msg is None or msg.arbitration_id != sens.frame_id or msg.is_extended_id:
                continue
            s = sens.decode(msg.data, decode_choices=False)
            tick = int(s["RigTick"])
            if last is not None and tick < last:        # the 16-bit tick wrapped
                base += 1 << 16
            last = tick
            k = base + tick                             # rig cycles of 1 ms
            lcu.sense(s["RigForkPos_mV"] * 1e-3, s["RigCylPress_mV"] * 1e-3)
            out = []
            if k % 100 == 0:
                out.append(can.Message(arbitration_id=diag.frame_id, is_extended_id=False,
                                       data=diag.encode({"LcuActiveDtc": lcu.dtc,
                                                         "LcuDtcCount": lcu.n_dtc})))
            if k % 50 == 0:
                vals = ({"LcuStat_Mux": 0, "LcuForkPos": lcu.x * 1e3,
                         "LcuForkTarget": lcu.target * 1e3} if page == 0 else
                        {"LcuStat_Mux": 1, "LcuCylPress": max(-100.0, min(700.0, lcu.p)),
                         "LcuPosError": (lcu.target - lcu.x) * 1e3})
                out.append(can.Message(arbitration_id=stat.frame_id, is_extended_id=False,
                                       data=stat.encode(vals, strict=False)))
                page ^= 1
            if k % 20 == 0:
                lcu.step(k * 1e-3)
                data = bytearray(cmd.encode({"LcuCmd_Crc": 0, "LcuCmd_Cnt": counter,
                                             "LcuPumpSpeed": lcu.rpm, "LcuValve": lcu.valve,
                                             "LcuState": lcu.state}))
                crc = compute_profile5_crc(bytes(data), a.data_id)
                data[0], data[1] = crc & 0xFF, crc >> 8
                counter = (counter + 1) % 256
                out.append(can.Message(arbitration_id=cmd.frame_id, is_extended_id=False,
                                       data=data))
            for m in out:                               # the command last
                bus.send(m)
    except KeyboardInterrupt:
        pass
    finally:
        bus.shutdown()
        print(f"lcu: stopped (state {lcu.state}, DTC 0x{lcu.dtc:06X})", file=sys.stderr,
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

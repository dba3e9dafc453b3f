# The wheel loader's boom on its second contract, SAE J1939 (wheel_loader_j1939.dbc): 29-bit
# ids from priority, PGN and source address; the implement controller at SA 0x27, the bench
# at SA 0x80 with its own NAME, answering address claims and requests (hil.contract.j1939);
# AUTOSAR E2E profile 2 on the command. The rig and its settings are the wheel_loader
# profile's (base:); this file adds only the mapping.
name: wheel_loader_j1939
base: wheel_loader
description: Wheel-loader boom lift (Rudzki 2025) on a J1939 implement-controller interface

contract:
  file: wheel_loader_j1939.dbc
  bench_node: HIL
  # NAME (J1939-81): arbitrary address capable 0, industry group 2 (construction), vehicle
  # system 0, function 0x82 (chosen: a test bench), ECU instance 0, manufacturer code
  # 0x7FF (chosen: none assigned), identity number 0x1F4A0
  j1939: {source_address: 0x80, name: 0x20008200FFE1F4A0}
  frames:
    BOOM_CMD:                      # PGN 0xFF20 from 0x27, 10 ms
      direction: command
      e2e: profile2
      data_ids: [0x20, 0x21, 0x22, 0x23, 0x24, 0x25, 0x26, 0x27, 0x28, 0x29, 0x2A, 0x2B, 0x2C, 0x2D, 0x2E, 0x2F]
      signals:
        BoomCmd_Crc: {role: crc}
        BoomCmd_Ctr: {role: counter}
        BoomValveCmd: {input: valve_cmd}          # % -> fraction -1..1
        PumpCmd: {input: pump_cmd}                # 0.4 % per bit -> fraction 0..1
        ErsCmd: {input: ers_cmd}
    BOOM_PRESS:                    # PGN 0xFF30 from 0x80, 10 ms
      direction: sensor
      signals:
        PressA1: {channel: p1, as: value}         # kPa
        PressB1: {channel: p2, as: value}
        PressA2: {channel: p3, as: value}
        PressB2: {channel: p4, as: value}
    BOOM_POS:                      # PGN 0xFF31 from 0x80, 10 ms
      direction: sensor
      signals:
        BoomCylPos: {channel: dl, as: value}      # 0.1 mm
        AccPress: {channel: p_acc, as: value}
        HilState: {role: state}
        HilTick: {role: tick}

# --- diagnostics (owner: hil.ecu's UDS server and DM messages; hil.contract.uds, .dm) ---
# docs/diagnostics.md. UDS on ISO 15765-4's first ECU ids (11-bit, beside the J1939
# frames); DM1/DM2 (J1939-73) from the implement controller's address 0x27. The DTCs, their
# SPNs and FMIs are in the description beside this file.
diagnostics:
  description: wheel_loader_j1939_diag.yaml

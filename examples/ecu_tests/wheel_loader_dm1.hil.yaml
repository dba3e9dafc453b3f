# Fault in, diagnosis out on J1939 (docs/diagnostics.md): an open wire on p1 of the wheel
# loader's J1939 contract; the implement controller (0x27) must broadcast DM1 with p1's
# SPN and FMI 19 (received network data in error: the pressures travel as values) within
# 0.1 s, and with p3's too once its wire opens (two DTCs: a BAM).
name: open wire on p1 in the wheel loader's DM1
profile: wheel_loader_j1939
mode: fast
ecu: reference
duration: 2.0
steps:
  - {at: 1.0, fault: {channel: p1, kind: open_wire}}
  - expect: {dm1: {spn: 520192, fmi: 19, source_address: 0x27}, after: 1.0, within: 0.1}
  - {at: 1.5, fault: {channel: p3, kind: open_wire}}
  - expect: {dm1: {spn: 520194, fmi: 19}, after: 1.5, within: 0.3}

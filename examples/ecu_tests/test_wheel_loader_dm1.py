"""ECU tests of the wheel loader's J1939 diagnosis (docs/diagnostics.md): the reference
controller, the implement controller at address 0x27 on the J1939 contract, broadcasts its
active DTCs in DM1 (SAE J1939-73). The bench opens a wire; the ECU must put the channel's
SPN with the right FMI in its DM1 (one DTC: one frame; two: a BAM), keep it in DM2 once
the wire is mended, and clear it on DM11. The bridge decodes every DM1 and DM2 on the bus
on the plant's clock (``hil_bench.dm1``, ``hil_bench.dm2``); in lockstep at exact times.

On this contract the pressures travel as values (kPa), as from a sensor node: the ECU sees
the value the contract gives a failed channel, not the wire, so an open wire is FMI 19
(received network data in error, J1939-73). The SPNs are the description's
(profiles/wheel_loader_j1939_diag.yaml), written here as numbers: a wrong one in the
description or the controller turns these red.
"""

import pytest

ECU = 0x27
P1_SPN, P3_SPN = 520192, 520194
FMI_NETWORK_DATA_IN_ERROR = 19


def _pairs(m):
    return [(d.spn, d.fmi) for d in m.dtcs]


@pytest.mark.hil(profile="wheel_loader_j1939")
def test_open_wire_on_p1_sets_its_spn_and_fmi_in_dm1(hil_bench):
    hil_bench.run_for(1.2)
    healthy = hil_bench.dm1(ECU)
    # the ECU spoke: a DM1 at start, no DTC, every lamp off
    assert healthy is not None and healthy.dtcs == ()
    assert healthy.lamps["amber"] == 0 and healthy.lamps["red"] == 0

    hil_bench.at(1.2, "fault", "p1", "open_wire")
    hil_bench.run_for(0.3)
    # set after the 20 ms debounce and sent at once (on change), one frame
    t = hil_bench.assert_dm1(P1_SPN, FMI_NETWORK_DATA_IN_ERROR, after=1.2, within=0.1)
    assert t > 1.2
    now = hil_bench.dm1(ECU)
    assert _pairs(now) == [(P1_SPN, FMI_NETWORK_DATA_IN_ERROR)]
    assert now.dtcs[0].oc == 1 and now.lamps["amber"] == 1 and now.transport == "single"

    # a second one: two DTCs, 10 bytes, through the transport protocol's BAM
    hil_bench.at(1.5, "fault", "p3", "open_wire")
    hil_bench.run_for(0.5)
    now = hil_bench.dm1(ECU)
    assert now.transport == "bam"
    assert sorted(_pairs(now)) == [(P1_SPN, 19), (P3_SPN, 19)]


@pytest.mark.hil(profile="wheel_loader_j1939")
def test_a_mended_wire_goes_to_dm2_and_dm11_clears_it(hil_bench):
    hil_bench.at(0.5, "fault", "p1", "open_wire")
    hil_bench.run_for(0.8)
    assert _pairs(hil_bench.dm1(ECU)) == [(P1_SPN, 19)]
    hil_bench.clear("p1")
    hil_bench.run_for(0.3)
    # mended: no longer active, DM1 empty at once; asked for, DM2 has it (occurred once)
    assert hil_bench.dm1(ECU).dtcs == ()
    hil_bench.j1939_request("DM2", ECU)
    hil_bench.run_for(0.1)
    prev = hil_bench.dm2(ECU)
    assert prev is not None and _pairs(prev) == [(P1_SPN, 19)] and prev.dtcs[0].oc == 1
    # DM11 clears them all: DM2 asked again is empty
    hil_bench.j1939_request("DM11", ECU)
    hil_bench.run_for(0.1)
    hil_bench.j1939_request("DM2", ECU)
    hil_bench.run_for(0.1)
    assert hil_bench.dm2(ECU).dtcs == ()
    assert len(hil_bench.dm_history("dm2", ECU)) == 2

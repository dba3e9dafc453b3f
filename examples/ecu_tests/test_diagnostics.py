"""ECU tests of the reference controller's diagnosis over UDS (docs/diagnostics.md): fault
in, diagnosis out. The bench opens a wire; the ECU must set its DTC, confirm it within the
test's time, report it with the right status bits, keep a snapshot of what the input read,
and clear it once the fault is gone and the tester asks. ``hil_bench.uds`` is udsoncan's
Client on the bench's bus; in lockstep each request is answered at an exact simulated time
(the bench holds between ``run_for`` calls).
"""

import math

import pytest
from udsoncan.exceptions import NegativeResponseException

# ISO 14229-1 DTC status bits
TF, TFTOC, PDTC, CDTC, TNCSLC, TFSLC, TNCTOC = (1 << i for i in range(7))


def _status(bench, name):
    """DTC ``name``'s status by 0x19 0x02 (mask 0xFF); 0 when it is not reported."""
    number = bench.diagnostics.dtcs[name].number
    r = bench.uds.get_dtc_by_status_mask(0xFF)
    return {d.id: d.status.get_byte_as_int() for d in r.service_data.dtcs}.get(number, 0)


def test_open_wire_on_p_cyl_confirms_its_dtc_within_half_a_second_and_clears(hil_bench):
    uds = hil_bench.uds
    number = hil_bench.diagnostics.dtcs["P_CYL_OPEN_WIRE"].number
    hil_bench.run_for(1.0)                          # lifting, every channel good
    # every test has run and passed: no DTC has a status bit
    assert uds.get_number_of_dtc_by_status_mask(0xFF).service_data.dtc_count == 0

    hil_bench.at(1.0, "fault", "p_cyl", "open_wire")
    hil_bench.run_for(0.05)
    # 50 ms later: failed and pending, not yet confirmed (the 100 ms confirmation)
    assert _status(hil_bench, "P_CYL_OPEN_WIRE") == TF | TFTOC | PDTC | TFSLC
    hil_bench.run_for(0.45)                         # t = 1.5 s: 0.5 s after the fault
    assert _status(hil_bench, "P_CYL_OPEN_WIRE") == TF | TFTOC | PDTC | CDTC | TFSLC
    assert [d.id for d in uds.get_dtc_by_status_mask(CDTC).service_data.dtcs] == [number]
    # the snapshot: what the input read when the test failed, the DS1103's open-input bias
    # of -1 V (count (-1 + 10) / 20 * 65536 = 29491, give or take its noise), value NaN
    snap = {s.did: s.data for s in
            uds.get_dtc_snapshot_by_dtc_number(number, 1).service_data.dtcs[0].snapshots}
    assert math.isnan(snap[hil_bench.diagnostics.did("p_cyl").id])
    assert snap[hil_bench.diagnostics.did("p_cyl_raw").id] == pytest.approx(29491, abs=4)
    # the machine stopped (the controller's own stop): a reset is allowed now
    uds.ecu_reset(1)
    st = _status(hil_bench, "P_CYL_OPEN_WIRE")
    assert st == TF | PDTC | CDTC | TFSLC | TNCTOC          # a new operation cycle

    # a clear while the wire is still open: set again after the debounce
    uds.clear_dtc()
    assert _status(hil_bench, "P_CYL_OPEN_WIRE") == TNCSLC | TNCTOC
    hil_bench.run_for(0.01)
    assert _status(hil_bench, "P_CYL_OPEN_WIRE") == TF | TFTOC | PDTC | TFSLC

    # the wire mended, then a clear: nothing left
    hil_bench.clear("p_cyl")
    hil_bench.run_for(0.05)
    assert _status(hil_bench, "P_CYL_OPEN_WIRE") & TF == 0
    uds.clear_dtc()
    hil_bench.run_for(0.05)
    assert uds.get_number_of_dtc_by_status_mask(0xFF).service_data.dtc_count == 0


def test_the_ecu_refuses_a_reset_while_the_machine_moves(hil_bench):
    hil_bench.run_for(1.0)                          # lifting: the pump turns
    with pytest.raises(NegativeResponseException) as e:
        hil_bench.uds.ecu_reset(1)
    assert e.value.response.code == 0x22            # conditions not correct
    assert hil_bench.uds.read_data_by_identifier_first(
        hil_bench.diagnostics.did("ecu_state").id) == "lift"

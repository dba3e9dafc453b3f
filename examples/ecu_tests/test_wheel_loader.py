"""ECU test on the wheel loader bench: the reference controller's ERS cycle (Rudzki 2025
Figure 11) with the accumulator pre-charged lower than the profile's 60 bar."""

import pytest

BAR = 1e5


@pytest.mark.hil(profile="wheel_loader",
                 ecu_args=["--cycle", "ers", "--target", "0.3", "--hold", "0.2"])
def test_ers_cycle_with_a_lower_pre_charge_still_lowers_the_boom(hil_bench):
    # before the first cycle: the accumulator's initial gas state follows the new pre-charge
    ack = hil_bench.set("acc.p0", "30 bar")
    assert ack["k"] == 0 and ack["old"] == pytest.approx(60 * BAR)
    hil_bench.run_for(8.5)
    # A (charge, then drop): the boom comes down to the controller's bottom (0.05 m) ...
    hil_bench.assert_reaches("dl", 0.05, tol=0.010, by=5.0)
    # ... and C + lift on the pump bring it back up to the 0.3 m target
    hil_bench.assert_reaches("dl", 0.3, tol=0.010, by=8.5)

#!/bin/sh
# guest_job_contracts.sh - the ECU-contract closed loops over vcan0 in the guest, by hand:
#   VCAN_WARM_RIGS="forklift wheel_loader" tests/vcan/run_guest.sh tests/vcan/guest_job_contracts.sh
# One step, "contracts": python -m pytest tests/test_ecu_contract.py -k vcan -rA with
# HIL_REQUIRE_VCAN=1: forklift_fd (CAN FD frames, vcan0's MTU 72) and wheel_loader_j1939
# (29-bit J1939 ids), `hil run --fast` against `hil controller`. Not in CI's guest run
# (guest_job.sh): two more bridge and controller starts would not fit its budget.
# Environment and step reporting as in guest_job.sh.
. "$VCAN_RUN/env.sh"
cd "$VCAN_REPO" || exit 2
PY=$VCAN_PYTHON
export HOME=/tmp PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 HIL_REQUIRE_VCAN=1 CI=${CI:-true}
export HIL_TEST_TIMEOUT_SCALE=${VCAN_TIMEOUT_SCALE:-4}
export NUMBA_CPU_NAME=generic NUMBA_CACHE_DIR="$VCAN_SHARE/numba"
now() { cut -d' ' -f1 /proc/uptime; }
t0=$(now)
echo "VCAN_GUEST_STEP contracts start at $t0 s"
timeout -k 5 "${VCAN_TIMEOUT:-480}" "$PY" -m pytest tests/test_ecu_contract.py -k vcan -rA -p no:cacheprovider $VCAN_JOB_ARGS
rc=$?
echo "VCAN_GUEST_STEP contracts rc=$rc s=$(awk -v a="$t0" -v b="$(now)" 'BEGIN{printf "%.1f", b-a}')"
exit $rc

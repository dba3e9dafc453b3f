#!/bin/sh
# guest_job_c_ecu.sh - only the C ECU and can-utils in the vcan guest (run_guest.sh JOB), by hand:
#   tests/vcan/run_guest.sh tests/vcan/guest_job_c_ecu.sh
# One step, "c_ecu": python -m pytest tests/test_c_ecu.py -rA with HIL_REQUIRE_VCAN=1 (CI's
# guest job, guest_job.sh, runs the same file beside the closed loop). Environment and step
# reporting as in guest_job.sh.
. "$VCAN_RUN/env.sh"
cd "$VCAN_REPO" || exit 2
PY=$VCAN_PYTHON
export HOME=/tmp PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 HIL_REQUIRE_VCAN=1 CI=${CI:-true}
export HIL_TEST_TIMEOUT_SCALE=${VCAN_TIMEOUT_SCALE:-4}
export NUMBA_CPU_NAME=generic NUMBA_CACHE_DIR="$VCAN_SHARE/numba"
[ -n "${VCAN_CAN_UTILS:-}" ] && export PATH="$VCAN_CAN_UTILS:$PATH"
export HIL_C_ECU_LOOP_SCALE=${VCAN_C_ECU_LOOP_SCALE:-0.1}
now() { cut -d' ' -f1 /proc/uptime; }
t0=$(now)
echo "VCAN_GUEST_STEP c_ecu start at $t0 s"
timeout -k 5 "${VCAN_TIMEOUT:-480}" "$PY" -m pytest tests/test_c_ecu.py -rA -p no:cacheprovider $VCAN_JOB_ARGS
rc=$?
echo "VCAN_GUEST_STEP c_ecu rc=$rc s=$(awk -v a="$t0" -v b="$(now)" 'BEGIN{printf "%.1f", b-a}')"
exit $rc

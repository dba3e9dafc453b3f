#!/bin/sh
# guest_job.sh - what the vcan guest runs, inside the chroot into the host root, with vcan0 up.
#
# run_guest.sh copies it to $VCAN_RUN/job.sh and writes $VCAN_RUN/env.sh beside it (the
# checkout, the python, the share). Steps, each announced as "VCAN_GUEST_STEP NAME rc=.. s=..":
#   smoke        tests/vcan/smoke_vcan.py: 1000 frames between two python-can processes
#   closed_loop  one pytest run (one python start: each costs tens of seconds under TCG),
#                with HIL_REQUIRE_VCAN=1 so a missing vcan0 fails instead of skipping:
#                tests/test_closed_loop.py -k socketcan (bridge + two controllers), and
#                tests/test_c_ecu.py (the C lift controller, candump, cansend, cangen; the
#                can-utils come from the unpack fetch.sh made, $VCAN_CAN_UTILS); each file
#                only if it exists in the checkout
# The exit status is 0 only if every step passed.
. "$VCAN_RUN/env.sh"
cd "$VCAN_REPO" || exit 2
PY=$VCAN_PYTHON
export HOME=/tmp PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 HIL_REQUIRE_VCAN=1 CI=${CI:-true}
# The closed-loop test multiplies its timeouts by this (python under TCG is 10-80x slower).
export HIL_TEST_TIMEOUT_SCALE=${VCAN_TIMEOUT_SCALE:-4}
# numba: the guest's CPU (qemu TCG) is not the host's, and code compiled for the host (AVX-512
# here) may not run under TCG, so the guest compiles for a generic x86-64 CPU into a cache on
# the writable share. tests/vcan/warm_numba.sh fills that cache on the host beforehand, with
# the same settings, so the guest finds the code compiled.
export NUMBA_CPU_NAME=generic NUMBA_CACHE_DIR="$VCAN_SHARE/numba"
# can-utils (candump, cansend, cangen) from the package unpacked on the host
[ -n "${VCAN_CAN_UTILS:-}" ] && export PATH="$VCAN_CAN_UTILS:$PATH"
# test_c_ecu.py's paced runs: simulated seconds per wall second (python under TCG cannot
# keep a 1 ms cycle; at this scale the cycle has 10 ms of wall time)
export HIL_C_ECU_LOOP_SCALE=${VCAN_C_ECU_LOOP_SCALE:-0.1}

now() { cut -d' ' -f1 /proc/uptime; }
# Each step runs under timeout(1), so a step that hangs fails with its name and the job still
# reports; the closed loop gets what is left of the guest's budget (VCAN_TIMEOUT) less 20 s.
end_at=$(awk -v u="$(now)" -v t="${VCAN_TIMEOUT:-480}" 'BEGIN{printf "%d", u + t - 20}')
rc_all=0
step() {
    name=$1; limit=$2; shift 2
    left=$(awk -v e="$end_at" -v u="$(now)" 'BEGIN{printf "%d", e - u}')
    [ "$limit" -le "$left" ] || limit=$left
    t0=$(now)
    echo "VCAN_GUEST_STEP $name start at $t0 s (limit $limit s)"
    if [ "$limit" -le 0 ]; then
        rc=124
    else
        timeout -k 5 "$limit" "$@"
        rc=$?
    fi
    [ "$rc" = 124 ] && echo "VCAN_GUEST_STEP $name TIMED OUT after $limit s"
    echo "VCAN_GUEST_STEP $name rc=$rc s=$(awk -v a="$t0" -v b="$(now)" 'BEGIN{printf "%.1f", b-a}')"
    [ "$rc" = 0 ] || rc_all=1
}

step smoke 180 "$PY" tests/vcan/smoke_vcan.py --channel vcan0 --frames 1000
files=""
for f in tests/test_closed_loop.py tests/test_c_ecu.py; do
    if [ -f "$f" ]; then files="$files $f"; else echo "VCAN_GUEST_STEP closed_loop: no $f in the checkout"; fi
done
if [ -n "$files" ]; then
    # -k: the socketcan variant of the closed loop, and every test of test_c_ecu.py
    step closed_loop 100000 "$PY" -m pytest $files -k "socketcan or c_ecu" -rA -p no:cacheprovider $VCAN_JOB_ARGS
fi
exit $rc_all

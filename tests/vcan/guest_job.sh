#!/bin/sh
# guest_job.sh - what the vcan guest runs, inside the chroot into the host root, with vcan0 up.
#
# run_guest.sh copies it to $VCAN_RUN/job.sh and writes $VCAN_RUN/env.sh beside it (the
# checkout, the python, the share). Steps, each announced as "VCAN_GUEST_STEP NAME rc=.. s=..":
#   smoke        tests/vcan/smoke_vcan.py: 1000 frames between two python-can processes
#   closed_loop  python -m pytest tests/test_closed_loop.py -k socketcan -rA, with
#                HIL_REQUIRE_VCAN=1 so a missing vcan0 fails instead of skipping (only if that
#                file exists in the checkout)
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
if [ -f tests/test_closed_loop.py ]; then
    step closed_loop 100000 "$PY" -m pytest tests/test_closed_loop.py -k socketcan -rA -p no:cacheprovider $VCAN_JOB_ARGS
else
    echo "VCAN_GUEST_STEP closed_loop absent (no tests/test_closed_loop.py in the checkout)"
fi
exit $rc_all

#!/usr/bin/env bash
# run_guest.sh - run a job over a real SocketCAN vcan0 inside a qemu guest.
#
#   tests/vcan/run_guest.sh [JOB.sh]          (default JOB: tests/vcan/guest_job.sh)
#
# For hosts whose kernel has no CAN (`ip link add dev vcan0 type vcan` -> "Unknown device
# type"). It boots Debian's stock kernel under qemu with a busybox initramfs
# (guest_init.sh), shares the host's root read-only and a results folder writable over 9p;
# the guest creates vcan0, chroots into the host root and runs JOB.sh there with /bin/sh,
# so the job sees this checkout and its virtual environment at the same paths as here.
#
# Environment (all optional):
#   VCAN_PYTHON   python the job uses (absolute; default: .venv/bin/python of the checkout if
#                 there is one, else python3 from PATH). tests/test_vcan_guest.py passes
#                 sys.executable, the python running pytest.
#   VCAN_TIMEOUT  seconds the guest may run, boot to power-off (default 480)
#   VCAN_BUDGET   seconds for this whole script; if set (and VCAN_TIMEOUT is not), the guest
#                 gets what is left of it after fetching and warming up, less 5 s.
#                 tests/test_vcan_guest.py sets 580 (it kills the script at 590).
#   VCAN_ACCEL    tcg | kvm (default: kvm only on an Intel/AMD KVM host, never on PVM; a kvm
#                 guest that does not reach /init within VCAN_KVM_BOOT_S (20 s) is killed and
#                 the run falls back to tcg)
#   VCAN_KERNEL_ARGS  extra kernel command-line arguments for the guest
#   VCAN_MEM, VCAN_SMP   guest memory in MiB (2048) and CPUs (1: the closed loop is a
#                 lock-step ping-pong between two processes, and one vCPU ran it faster
#                 under TCG than two: 213 s against 255 s, side by side on a loaded host)
#   VCAN_CACHE    where packages, the initramfs and the run folder live
#                 (default: <checkout>/.ci/cache/vcan, ignored by git)
#   VCAN_KEEP     1 = keep the run folder (.ci/cache/vcan/share/run.XXXXXX) even if it passed
#   VCAN_JOB_ARGS extra words put in the job's environment as $VCAN_JOB_ARGS
#   VCAN_TIMEOUT_SCALE  HIL_TEST_TIMEOUT_SCALE for the closed-loop test in the guest (4)
#   VCAN_C_ECU_LOOP_SCALE  HIL_C_ECU_LOOP_SCALE for test_c_ecu.py's paced runs in the guest
#                 (0.1: simulated seconds per wall second)
#   VCAN_WARM     0 = do not compile the guest's numba cache on the host first (default 1)
#   VCAN_WARM_RIGS  rigs warm_numba.py compiles (default: forklift, the closed-loop test's rig)
#
# Prints the job's output, then one line
#   VCAN_GUEST_RUN {"status": ..., "job_rc": ..., "accel": ..., "wall_s": ..., ...}
# and exits with the job's status; 124 if the guest timed out, 3 if the guest failed before
# or around the job (see the status), 1 for a missing package (fetch.sh names it).
# The guest is killed on every way out of this script (normal end, error, timeout, signal).
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
job=${1:-$here/guest_job.sh}
job=$(cd "$(dirname "$job")" && pwd)/$(basename "$job")
cache=${VCAN_CACHE:-$repo/.ci/cache/vcan}
timeout_s=${VCAN_TIMEOUT:-480}
budget_s=${VCAN_BUDGET:-}
mem=${VCAN_MEM:-2048}
smp=${VCAN_SMP:-1}
t_start=$(date +%s.%N)

log() { echo "vcan-guest-host: $*" >&2; }
elapsed() { awk -v a="$t_start" -v b="$(date +%s.%N)" 'BEGIN{printf "%.1f", b-a}'; }

[ -f "$job" ] || { log "no job script $job"; exit 2; }
case "$repo$cache" in *[[:space:]]*)
    log "the checkout and cache paths must not contain spaces (they go on the kernel command line)"; exit 2;;
esac

# --- packages (qemu, kernel, busybox) and the initramfs -----------------------------------
# One run at a time prepares the cache (a lock, so two runs in one checkout do not unpack
# over each other); each run then has its own run folder, so they may boot side by side.
mkdir -p "$cache"
exec 9>"$cache/prepare.lock"
flock 9
fetch_out=$("$here/fetch.sh" "$cache")        # exits non-zero naming what is missing
eval "$(tail -n1 <<<"$fetch_out")"            # VCAN_KERNEL_PKG, _KERNEL_DIR, _BUSYBOX, _CAN_UTILS
vmlinuz=$(ls "$VCAN_KERNEL_DIR"/boot/vmlinuz-* | head -n1)
initrd=$cache/initramfs.cpio
"$here/build_initramfs.sh" "$VCAN_KERNEL_DIR" "$VCAN_BUSYBOX" "$initrd"

# --- the python the job uses -----------------------------------------------------------------
py=${VCAN_PYTHON:-}
if [ -z "$py" ]; then
    if [ -x "$repo/.venv/bin/python" ]; then py=$repo/.venv/bin/python; else py=$(command -v python3); fi
fi
case "$py" in /*) ;; *) py=$(command -v "$py") ;; esac
[ -x "$py" ] || { log "VCAN_PYTHON $py is not an executable"; exit 2; }

# --- the writable share: run.XXXXXX/ is this run's folder, numba/ a kept cache ------------
# A run folder is removed when its run passed, kept (for a look) when it failed; kept ones
# older than a day are removed here.
share=$cache/share
mkdir -p "$share/numba"
find "$share" -maxdepth 1 -name 'run.*' -type d -mtime +0 -exec rm -rf {} + 2>/dev/null || true
run=$(mktemp -d "$share/run.XXXXXX")
cp "$job" "$run/job.sh"
{
    printf 'VCAN_REPO=%q\n' "$repo"
    printf 'VCAN_PYTHON=%q\n' "$py"
    printf 'VCAN_SHARE=%q\n' "$share"
    printf 'VCAN_CAN_UTILS=%q\n' "$VCAN_CAN_UTILS"
    printf 'VCAN_JOB_ARGS=%q\n' "${VCAN_JOB_ARGS:-}"
    printf 'VCAN_TIMEOUT_SCALE=%q\n' "${VCAN_TIMEOUT_SCALE:-4}"
    printf 'VCAN_C_ECU_LOOP_SCALE=%q\n' "${VCAN_C_ECU_LOOP_SCALE:-0.1}"
    printf 'VCAN_TIMEOUT=%q\n' "$timeout_s"
} >"$run/env.sh"

# --- numba: compile on the host what the guest will load (see warm_numba.py) --------------
nbi_list() { find "$share/numba" -name '*.nbi' -printf '%P %T@\n' 2>/dev/null | LC_ALL=C sort; }
warm_line=""
if [ "${VCAN_WARM:-1}" != 0 ]; then
    warm_line=$(cd "$repo" && VCAN_WARM_RIGS=${VCAN_WARM_RIGS:-forklift} NUMBA_CPU_NAME=generic NUMBA_CACHE_DIR="$share/numba" \
                "$py" "$here/warm_numba.py" 2>"$run/warm.err" | grep '^VCAN_NUMBA_WARM' || true)
    [ -n "$warm_line" ] || { log "warm_numba.py failed:"; cat "$run/warm.err" >&2; }
    echo "$warm_line"
fi
nbi_list >"$run/nbi.before"
flock -u 9
if [ -n "$budget_s" ] && [ -z "${VCAN_TIMEOUT:-}" ]; then
    timeout_s=$(awk -v b="$budget_s" -v a="$t_start" -v n="$(date +%s.%N)" 'BEGIN{printf "%d", b - (n - a) - 5}')
    [ "$timeout_s" -ge 60 ] || { log "budget of ${budget_s} s used up before the guest could boot"; exit 124; }
fi
printf 'VCAN_TIMEOUT=%q\n' "$timeout_s" >>"$run/env.sh"   # the job's own deadline (last one wins)

# Folders the guest must see even if they lie under /tmp or /run (where it mounts tmpfs):
# the checkout, the share, and the prefix of the python (its venv or installation).
pyprefix=$("$py" -c 'import sys; print(sys.prefix); print(sys.base_prefix)' | tr '\n' ',')
keep="$repo,$share,${pyprefix%,}"
case "$keep" in *[[:space:]]*) log "paths with spaces are not supported: $keep"; exit 2;; esac

# --- acceleration ------------------------------------------------------------------------------
accel=${VCAN_ACCEL:-}
if [ -z "$accel" ]; then
    accel=tcg
    # /dev/kvm can belong to a hypervisor that does not boot a stock kernel (PVM: the guest
    # hangs after the BIOS). Use KVM only for the ordinary Intel/AMD modules.
    if [ -w /dev/kvm ] && [ ! -d /sys/module/kvm_pvm ] \
       && { [ -d /sys/module/kvm_intel ] || [ -d /sys/module/kvm_amd ]; }; then
        accel=kvm
    fi
fi

qpid=""
cleanup() {
    # While the guest runs ($qpid, the timeout(1) around qemu, not yet reaped): kill qemu (its
    # pid file) and the timeout. Nothing to do once the guest has been waited for.
    if [ -n "$qpid" ] && kill -0 "$qpid" 2>/dev/null; then
        if [ -f "$run/qemu.pid" ]; then kill -9 "$(cat "$run/qemu.pid")" 2>/dev/null || true; fi
        kill -9 "$qpid" 2>/dev/null || true
        wait "$qpid" 2>/dev/null || true
    fi
    qpid=""
}
trap cleanup EXIT
trap 'log "signal: killing the guest"; cleanup; exit 130' INT TERM HUP

# boot ACCEL: start qemu in the background under timeout; sets qpid.
# (multidevs=remap: the host root spans several filesystems whose inode numbers collide, e.g.
# /proc and /sys; without it the guest's 9p client takes them for one folder.)
boot() {
    local acc=$1 accel_args
    if [ "$acc" = kvm ]; then accel_args=(-accel kvm -cpu host); else accel_args=(-accel tcg -cpu max); fi
    rm -f "$run/console.log" "$run/qemu.pid"
    timeout --kill-after=10 "$timeout_s" \
        qemu-system-x86_64 "${accel_args[@]}" -m "$mem" -smp "$smp" \
            -nodefaults -no-user-config -display none -monitor none -no-reboot \
            -serial "file:$run/console.log" -pidfile "$run/qemu.pid" \
            -kernel "$vmlinuz" -initrd "$initrd" \
            -append "console=ttyS0 loglevel=4 panic=-1 rdinit=/init ${VCAN_KERNEL_ARGS:-} hilshare=$share hilrun=$run hilkeep=$keep" \
            -virtfs local,path=/,mount_tag=hostroot,security_model=none,readonly=on,multidevs=remap \
            -virtfs "local,path=$share,mount_tag=hilshare,security_model=none" \
        >"$run/qemu.out" 2>&1 </dev/null &
    qpid=$!
}

log "booting $VCAN_KERNEL_PKG with $accel ($(( mem )) MiB, $smp CPUs, timeout ${timeout_s} s), job $job, python $py"
t_boot=$(date +%s.%N)
boot "$accel"
if [ "$accel" = kvm ]; then
    # Do not wait on a KVM that hangs: no "init started" within VCAN_KVM_BOOT_S -> use tcg.
    for _ in $(seq $(( ${VCAN_KVM_BOOT_S:-20} * 5 ))); do
        grep -q "vcan-guest: .* init started" "$run/console.log" 2>/dev/null && break
        kill -0 "$qpid" 2>/dev/null || break
        sleep 0.2
    done
    if ! grep -q "vcan-guest: .* init started" "$run/console.log" 2>/dev/null; then
        log "kvm guest did not reach /init; falling back to tcg"
        cleanup
        accel=tcg
        t_boot=$(date +%s.%N)
        boot tcg
    fi
fi
set +e
wait "$qpid"
qrc=$?
set -e
qpid=""
guest_s=$(awk -v a="$t_boot" -v b="$(date +%s.%N)" 'BEGIN{printf "%.1f", b-a}')

# --- results -------------------------------------------------------------------------------
status=$(cat "$run/guest.status" 2>/dev/null || echo "failed: no status (the guest did not finish)")
job_rc=$(cat "$run/job.rc" 2>/dev/null || echo "")
if [ "$qrc" = 124 ] || [ "$qrc" = 137 ]; then status="failed: timed out after ${timeout_s} s"; fi

echo "----- guest job output ($run/job.log) -----"
cat "$run/job.log" 2>/dev/null || echo "(no job output)"
echo "----- end of guest job output -----"
if [ "$status" != ok ]; then
    echo "----- guest console (last 40 lines of $run/console.log) -----"
    tail -n 40 "$run/console.log" 2>/dev/null || true
    echo "----- qemu ($run/qemu.out) -----"
    cat "$run/qemu.out" 2>/dev/null || true
fi

# numba functions the guest compiled itself (index files it wrote or rewrote): 0 = all hits
nbi_list >"$run/nbi.after"
guest_compiled=$(LC_ALL=C comm -13 "$run/nbi.before" "$run/nbi.after" | wc -l)

# Guest-side times (seconds of guest uptime) from guest.times: init, vcan_up, job_done.
gt() { awk -v k="$1" '$1==k{print $2}' "$run/guest.times" 2>/dev/null | head -n1; }
printf 'VCAN_GUEST_RUN {"status": "%s", "job_rc": %s, "qemu_rc": %s, "accel": "%s", "kernel": "%s", "guest_s": %s, "wall_s": %s, "uptime_init_s": %s, "uptime_vcan_up_s": %s, "uptime_job_done_s": %s, "guest_numba_compiled": %s}\n' \
    "$status" "${job_rc:-null}" "$qrc" "$accel" "$VCAN_KERNEL_PKG" "$guest_s" "$(elapsed)" \
    "$(gt init || true)" "$(gt vcan_up || true)" "$(gt job_done || true)" "$guest_compiled" | sed 's/: ,/: null,/g; s/: }/: null}/g'

if [ "$status" = ok ] && [ "${job_rc:-3}" = 0 ] && [ "${VCAN_KEEP:-0}" = 0 ]; then
    rm -rf "$run"
else
    log "run folder kept: $run"
fi
if [ "$status" = ok ]; then exit "${job_rc:-3}"; fi
case "$status" in *"timed out"*) exit 124 ;; esac
exit 3

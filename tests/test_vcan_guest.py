"""The closed loop over a real SocketCAN vcan0, on this host or in a qemu guest (issue 6).

Where the host has vcan0, or can create it (root, a kernel with CAN), the checks run here:
the two-process python-can smoke test (tests/vcan/smoke_vcan.py) and the socketcan variant
of the closed-loop test (tests/test_closed_loop.py -k socketcan, HIL_REQUIRE_VCAN=1).

Otherwise (this project's machines: the kernel has no CAN) tests/vcan/run_guest.sh boots
Debian's stock kernel under qemu, creates vcan0 in the guest and runs the same two checks
there, with this python (sys.executable) over the host's root shared read-only. A missing qemu
or kernel package fails this test, naming what is missing; it never skips.

The result lines (VCAN_GUEST_RUN, VCAN_SMOKE_RESULT, CLOSED_LOOP_RESULT, the guest's pytest
summary) and the measured duration are written straight to the terminal, so they show in
CI's output without -s.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VCAN_DIR = REPO / "tests" / "vcan"
CLOSED_LOOP = REPO / "tests" / "test_closed_loop.py"
SMOKE_FRAMES = 1000
# Budget of the whole guest step (fetch, warm-up, boot, job, power-off): issue 6 asks for
# < 10 min. run_guest.sh gets 580 s (VCAN_BUDGET), the guest what is left after fetching.
STEP_BUDGET_S = 600


def result_lines(text: str, tag: str) -> list[dict]:
    """The JSON objects of every line 'TAG {json}' in text (anywhere in the line)."""
    out = []
    for line in text.splitlines():
        i = line.find(tag + " {")
        if i >= 0:
            out.append(json.loads(line[i + len(tag) + 1:]))
    return out


def host_vcan() -> tuple[bool, bool, str]:
    """(vcan0 usable here, created by us, how). Tries `ip link add` as root."""
    if Path("/sys/class/net/vcan0").exists():
        return True, False, "vcan0 already present on the host"
    ip = shutil.which("ip")
    if os.geteuid() != 0 or ip is None:
        return False, False, "no vcan0 on the host, and not root (or no ip) to create it"
    if shutil.which("modprobe"):
        subprocess.run(["modprobe", "vcan"], capture_output=True)
    r = subprocess.run([ip, "link", "add", "dev", "vcan0", "type", "vcan"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        return False, False, f"host kernel cannot create vcan0: {r.stderr.strip()}"
    subprocess.run([ip, "link", "set", "up", "vcan0"], check=True)
    return True, True, "vcan0 created on the host"


def earlier_transport_results(request) -> list[str]:
    """What test_closed_loop.py's transports did earlier in this pytest run (host side)."""
    tr = request.config.pluginmanager.get_plugin("terminalreporter")
    lines = []
    if tr is None:
        return lines
    for outcome in ("passed", "failed", "skipped", "error"):
        for rep in tr.stats.get(outcome, []):
            nodeid = getattr(rep, "nodeid", "")
            if "test_closed_loop.py" in nodeid and getattr(rep, "when", "call") in ("call", "setup"):
                if outcome == "passed" and rep.when != "call":
                    continue
                why = ""
                if outcome == "skipped" and isinstance(rep.longrepr, tuple):
                    why = f" ({rep.longrepr[2]})"
                lines.append(f"{outcome.upper()} {nodeid}{why}")
    return lines


def check_smoke(res: list[dict]) -> dict:
    assert res, "no VCAN_SMOKE_RESULT line: the smoke test did not finish"
    r = res[-1]
    assert r["frames_sent"] == SMOKE_FRAMES, r
    assert r["frames_received"] == r["frames_sent"], r
    assert r["in_order"], r
    assert r["kernel_drops"] == 0, r
    # the drop counter was exercised on the probe socket and read two ways
    assert r["probe_drops_meminfo"] > 0, r
    assert r["probe_drops_rxq_ovfl"] == r["probe_drops_meminfo"], r
    assert r["probe_received"] + r["probe_drops_meminfo"] == r["frames_sent"], r
    assert r["passed"], r["problems"]
    return r


def check_closed_loop(output: str, res: list[dict]) -> dict:
    """The guest's (or host's) pytest run of test_closed_loop.py -k socketcan: it passed (that
    test asserts lift/hold/lower, the decoded position, the watchdog), and its counts agree."""
    import re
    assert re.search(r"^PASSED \S*test_closed_loop\.py::\S*\[socketcan\]", output, re.M), \
        "test_closed_loop.py's socketcan variant did not pass"
    assert not re.search(r"^SKIPPED ", output, re.M), "the socketcan closed-loop test was skipped"
    assert res, "no CLOSED_LOOP_RESULT line from the socketcan closed-loop test"
    r = res[-1]
    assert r["transport"] == "socketcan", r
    assert r["frames_sent"] > 0 and r["frames_sent"] == r["frames_received"], r
    assert r["commands_sent"] == r["commands_received"], r
    assert r["kernel_drops"] == 0, r          # read from the sockets (SO_MEMINFO), not None
    assert r["rejected"] == 0 and r["missed_ticks"] == 0, r
    assert r["watchdog_events"] >= 1 and r["resume_events"] >= 1, r
    tol = r.get("position_tolerance_m") or 0.5e-3   # the closed-loop test's own tolerance
    assert r["max_position_error_m"] is not None and r["max_position_error_m"] < tol, r
    return r


def summary_lines(text: str) -> list[str]:
    """The lines of a run's output that CI should show: result lines, step times, the fetch and
    boot progress, and the inner pytest's short summary and closing line."""
    import re
    keep = []
    for ln in text.splitlines():
        if ln.startswith("VCAN_GUEST_STEP") and " start at " in ln:
            continue
        if (ln.startswith(("VCAN_", "vcan-fetch:", "vcan-guest-host:", "vcan-initramfs:",
                           "PASSED ", "FAILED ", "SKIPPED ", "ERROR "))
                or "CLOSED_LOOP_RESULT" in ln
                or re.match(r"^=+ .*\b(passed|failed|skipped|error|errors|deselected)\b.* =+$", ln)):
            keep.append(ln)
    return keep


def run(cmd: list[str], env: dict, timeout: float) -> tuple[int, str]:
    """Run cmd in its own process group; on timeout kill the whole group (the guest too)."""
    p = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGTERM)   # run_guest.sh's trap kills qemu
        try:
            out, _ = p.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            out, _ = p.communicate()
        out += f"\n(killed after {timeout:.0f} s)"
        return 124, out
    return p.returncode, out


def test_closed_loop_over_vcan(request, capsys):
    t0 = time.monotonic()
    ok, created, how = host_vcan()
    env = dict(os.environ, HIL_REQUIRE_VCAN="1", PYTHONUNBUFFERED="1")
    report: list[str] = []
    try:
        if ok:
            where = "host"
            rc1, out1 = run([sys.executable, str(VCAN_DIR / "smoke_vcan.py"), "--channel", "vcan0",
                             "--frames", str(SMOKE_FRAMES)], env, 300)
            out = out1
            rc2 = 0
            if CLOSED_LOOP.exists():
                rc2, out2 = run([sys.executable, "-m", "pytest", str(CLOSED_LOOP), "-k", "socketcan",
                                 "-rA", "-p", "no:cacheprovider"], env, 600)
                out += "\n" + out2
            rc = rc1 or rc2
        else:
            where = "qemu guest"
            env["VCAN_PYTHON"] = sys.executable
            env.setdefault("VCAN_BUDGET", str(STEP_BUDGET_S - 20))
            rc, out = run(["bash", str(VCAN_DIR / "run_guest.sh")], env, STEP_BUDGET_S - 10)
    finally:
        if created:
            subprocess.run(["ip", "link", "delete", "vcan0"], capture_output=True)
    dur = time.monotonic() - t0

    report.append(f"vcan: {how}; ran on the {where}")
    for ln in earlier_transport_results(request):
        report.append(f"vcan: host run of the closed loop: {ln}")
    report.extend(summary_lines(out))
    report.append(f"VCAN_STEP_DURATION {json.dumps({'where': where, 'seconds': round(dur, 1)})}")
    with capsys.disabled():
        print("\n" + "\n".join(report), flush=True)

    if rc != 0:
        pytest.fail(f"vcan run on the {where} failed (exit {rc}):\n{out[-6000:]}")
    if where == "qemu guest":
        g = result_lines(out, "VCAN_GUEST_RUN")
        assert g and g[-1]["status"] == "ok" and g[-1]["job_rc"] == 0, g
    check_smoke(result_lines(out, "VCAN_SMOKE_RESULT"))
    if CLOSED_LOOP.exists():
        check_closed_loop(out, result_lines(out, "CLOSED_LOOP_RESULT"))

"""The bench's DBC text of every shipped profile's contract (``Contract.dbc_text``, attached
to each MCAP log and read back by ``hil export``) is a DBC cantools reads: every frame with
its id, id type, FD flag, length and signals."""

from __future__ import annotations

import cantools
import pytest

from hil.profiles import PROFILE_DIR, load_profile
from hil.contract.dbc import contract_for
from hil.profiles import shipped_profiles

PROFILES = shipped_profiles()


@pytest.mark.parametrize("name", PROFILES)
def test_the_contract_dbc_text_reads_back(name):
    c = contract_for(load_profile(name), warn=None)
    db = cantools.database.load_string(c.dbc_text(), "dbc")
    got = {m.name: (m.frame_id, m.is_extended_frame, m.is_fd, m.length,
                    sorted(s.name for s in m.signals)) for m in db.messages}
    want = {f.name: (f.frame_id, f.extended, f.is_fd, f.dlc,
                     sorted(s.name for s in f.message.signals)) for f in c.frames}
    assert got == want


def test_forklift_fd_has_fd_frames():
    """The FD profile is the case cantools could not read back (VFrameFormat written
    without its definition): its frames are FD."""
    c = contract_for(load_profile("forklift_fd"), warn=None)
    assert c.has_fd and "forklift_fd" in PROFILES
    db = cantools.database.load_string(c.dbc_text(), "dbc")
    assert all(m.is_fd for m in db.messages)


def test_hil_export_of_an_fd_log_reads_the_dbc_it_attached(tmp_path):
    """A forklift_fd bench run's log attaches the bench's DBC; hil export reads it back, so
    the MF4's decoded signals carry their units (before, cantools refused that DBC and the
    export said its signals have no units)."""
    import subprocess
    import sys

    from hil.commands.export import export
    log = tmp_path / "fd.mcap"
    r = subprocess.run([sys.executable, "-m", "hil.cli", "run", "--profile", "forklift_fd",
                        "--fast", "--duration", "0.05", "--bus", "virtual", "--log", str(log)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    res = export(log, "mf4")
    assert res["dbc_unread"] == [] and res["signals"] > 0, res

"""``load_session(path, profile)``: one entry for every session format, by file suffix.

- ``.csv`` with ``NAME.yaml`` beside it -> hil.io.session_csv when its header is
  ``name[unit],...``; a CSV with python-can's header (``timestamp,arbitration_id,...``) is a
  CAN trace; any other CSV is refused with one line saying what each needs;
- ``.mcap`` -> hil.io.session_mcap (our own logs);
- ``.asc .blf .log .trc .mf4`` -> hil.io.cantrace (decoded with the profile's DBC).

``profile`` is a :class:`hil.profiles.Profile`, a profile name/path, or None (then the CSV
sidecar's or the MCAP's profile is loaded).
"""

from __future__ import annotations

import re
from pathlib import Path

from hil.profiles import load_profile
from hil.config.textfile import decode_text
from hil.errors import HilError
from hil.io.cantrace import TRACE_SUFFIXES, load_trace_session
from hil.io.mcap_read import read_mcap
from hil.io.session import Session
from hil.io.session_csv import load_csv
from hil.io.session_mcap import load_mcap_session


def _profile(profile):
    if profile is None or hasattr(profile, "model"):
        return profile
    return load_profile(profile)


CAN_CSV_HEADER = "timestamp,arbitration_id,extended,remote,error,dlc,data"
_SESSION_CELL = re.compile(r"^[A-Za-z_][A-Za-z0-9_.]*\s*\[[^\]]*\]$")


def csv_kind(path: Path) -> str | None:
    """"session" when the header's first cell is ``name[unit]`` (load_csv then says what a
    session CSV needs, e.g. time first), "trace" for python-can's CSV header, else None.
    A byte-order mark, quotes and blanks around the first cell do not count."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
    except OSError as e:
        raise HilError(f"{path}: -: cannot open ({e.strerror})") from None
    try:
        text, _ = decode_text(head, str(path))
    except HilError:
        text = head.decode("utf-8", errors="replace")
    first = text.lstrip("\ufeff").splitlines()[:1]
    cell = first[0].split(",", 1)[0].strip().strip('"').strip() if first else ""
    if _SESSION_CELL.match(cell):
        return "session"
    if first and first[0].replace(" ", "").lower().startswith("timestamp,arbitration_id"):
        return "trace"
    return None


def load_session(path, profile=None, dbc=None) -> Session:
    p = Path(path)
    if not p.exists():
        raise HilError(f"{path}: -: no such session file")
    suffix = p.suffix.lower()
    prof = _profile(profile)
    if suffix == ".csv":
        kind = csv_kind(p)
        if kind == "session":
            return load_csv(p, prof)
        if kind != "trace":
            raise HilError(f"{path}: line 1: neither a session CSV (header 't[s],name[unit],...', "
                           f"time first) nor a python-can CSV trace (header '{CAN_CSV_HEADER}')")
        if prof is None:
            raise HilError(f"{path}: -: a CAN trace needs --profile (its DBC decodes the frames)")
        return load_trace_session(p, prof, dbc)
    if suffix == ".mcap":
        if prof is None:
            name = read_mcap(p, topics=[]).metadata.get("hil", {}).get("profile")
            prof = _profile(name) if name else None
        return load_mcap_session(p, prof)
    if suffix in TRACE_SUFFIXES:
        if prof is None:
            raise HilError(f"{path}: -: a CAN trace needs --profile (its DBC decodes the frames)")
        return load_trace_session(p, prof, dbc)
    raise HilError(f"{path}: -: unknown session format '{suffix}' (csv, mcap, asc, blf, log, trc, mf4)")

"""Property-based (Hypothesis): whatever bytes or numbers come in, the CSV + sidecar loader,
the session check, the profile loader and the command line's numeric options give a result
or one line (HilError / exit 2), never a traceback. Example counts are small (the suite
stays fast); each property still meets the inputs that broke the loaders by hand: other
encodings, byte-order marks, NUL bytes, quotes, inf/nan, huge and negative numbers."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from hil.cli import build_parser
from hil.profiles import PROFILE_DIR, load_profile
from hil.errors import HilError
from hil.io.sessions import load_session
from hil.io.checks import check_session
from tests.io_testrig import make_profile

SETTINGS = settings(max_examples=200, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
HEAD = "t[s],speed_ref[rpm],valve_open[-],p_cyl[bar],x_fork[mm]"


@pytest.fixture(scope="module")
def prof(tmp_path_factory):
    return make_profile(tmp_path_factory.mktemp("prof"))


numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                    st.integers(-10**30, 10**30).map(str),
                    st.sampled_from(["", "nan", "inf", "-inf", "1e999", "1,5", "0x10", " 3 ", "1_000"]))
cells = st.one_of(numbers, st.text(max_size=8), st.sampled_from(['"', '""', '"1"', "µ", "\x00", "\ufeff"]))
encodings = st.sampled_from(["utf-8", "utf-8-sig", "latin-1", "cp1252", "utf-16", "ascii-replace"])


def _encode(text: str, enc: str) -> bytes:
    if enc == "ascii-replace":
        return text.encode("ascii", errors="replace")
    return text.encode(enc, errors="replace")


@st.composite
def session_csv(draw):
    """A session CSV: a real header (sometimes mutated) and rows of numbers and junk."""
    head = draw(st.sampled_from([HEAD, HEAD, HEAD.replace("t[s]", "t[ms]"), "\ufeff" + HEAD, None]))
    if head is None:
        head = draw(st.text(max_size=40))
    n = draw(st.integers(0, 40))
    bad_row = draw(st.sampled_from([3, 30, 10**6]))        # 1 in N rows is junk
    bad_cell = draw(st.sampled_from([4, 40, 10**6]))       # 1 in N cells is any number or text
    good = st.one_of(st.floats(-1e4, 1e4).map(lambda v: f"{v:.3f}"), st.just(""))
    rows = []
    for k in range(n):
        if draw(st.integers(0, bad_row - 1)) == 0:
            rows.append(",".join(draw(st.lists(cells, min_size=0, max_size=7))))
        else:
            rows.append(",".join([f"{k * 1e-3:.3f}"] + [
                draw(numbers if draw(st.integers(0, bad_cell - 1)) == 0 else good) for _ in range(4)]))
    text = "\n".join([head] + rows) + draw(st.sampled_from(["", "\n", "\r\n"]))
    return _encode(text, draw(encodings))


sidecars = st.one_of(
    st.none(), st.just(b"profile: io_testrig\n"), st.just(b"description: Pr\xfcfstand 3\n"),
    st.binary(max_size=60),
    st.builds(lambda p, d: f"profile: {p}\ndescription: {d}\n",
              st.sampled_from(["io_testrig", "wheel_loader", "nosuch", "[1, 2]", "{a: 1}", "''", "\x00"]),
              st.text(max_size=20)).map(lambda s: s.encode("utf-8", errors="replace")),
    st.builds(lambda k, v: f"conditions:\n  {k}: {v}\n".encode("latin-1", errors="replace"),
              st.sampled_from(["load.m", "nosuch.x", "x"]),
              st.sampled_from(["{value: 1.2, unit: t}", "3", "{value: x, unit: t}", "[1]", "{}"])))


@SETTINGS
@given(data=session_csv(), side=sidecars)
def test_csv_and_sidecar_give_a_session_or_one_line(tmp_path, prof, data, side):
    p = tmp_path / "s.csv"
    p.write_bytes(data)
    y = p.with_suffix(".yaml")
    if side is None:
        y.unlink(missing_ok=True)
    else:
        y.write_bytes(side)
    try:
        s = load_session(p, prof)
    except HilError as e:
        assert "\n" not in str(e) and str(e).startswith(str(p.with_suffix("")))   # s.csv or s.yaml
        event("loader refused")
        return
    assert s.t.size >= 1 and all(v.shape == s.t.shape for v in s.commands.values())
    try:
        check_session(s, prof)
    except HilError as e:
        assert "\n" not in str(e)
        event("check refused")
        return
    event("judged")
    # a session the check passes has finite commands and judgeable channels
    assert all(math.isfinite(x) for v in s.commands.values() for x in v)


PROFILE_TEXT = (PROFILE_DIR / "forklift.yaml").read_text()
PROFILE_LINES = PROFILE_TEXT.splitlines(keepends=True)


@st.composite
def mutated_profile(draw):
    """The forklift profile with one line's value replaced, or random bytes spliced in."""
    lines = list(PROFILE_LINES)
    i = draw(st.integers(0, len(lines) - 1))
    how = draw(st.integers(0, 2))
    if how == 0 and ":" in lines[i]:
        key = lines[i].split(":", 1)[0]
        val = draw(st.one_of(numbers, st.text(max_size=12), st.sampled_from(
            ["", "~", "[]", "{}", "-1", "0", ".nan", ".inf", "{value: x, unit: bar, source: s}",
             "{value: 1, unit: nosuch, source: s}", "{value: 1, unit: bar}", "2024-13-45"])))
        lines[i] = f"{key}: {val}\n"
        raw = "".join(lines).encode("utf-8", errors="replace")
    elif how == 1:
        raw = "".join(lines).encode() + draw(st.binary(max_size=20))
        cut = draw(st.integers(0, len(raw)))
        raw = raw[:cut] + draw(st.binary(min_size=1, max_size=8)) + raw[cut:]
    else:
        raw = draw(st.binary(max_size=200))
    return raw


@SETTINGS
@given(raw=mutated_profile())
def test_profile_loader_gives_a_profile_or_one_line(tmp_path, raw):
    p = tmp_path / "p.yaml"
    p.write_bytes(raw)
    try:
        prof = load_profile(p)
    except HilError as e:
        assert "\n" not in str(e) and str(e).startswith(str(p)), str(e)
        event("refused")
        return
    event("loaded")
    assert prof.model.name == "forklift" and all(math.isfinite(v) for v in prof.values.values())


NUMERIC = {  # option: (argv prefix, attribute, accepts)
    "--duration": (["run", "--profile", "f"], "duration", lambda v: math.isfinite(v) and v > 0),
    "--period": (["run", "--profile", "f"], "period", lambda v: math.isfinite(v) and v > 0),
    "--scale": (["run", "--profile", "f"], "scale", lambda v: math.isfinite(v) and v > 0),
    "--watchdog-cycles": (["run", "--profile", "f"], "watchdog_cycles", lambda v: isinstance(v, int) and v >= 1),
    "--trace-every": (["run", "--profile", "f"], "trace_every", lambda v: isinstance(v, int) and v >= 0),
    "--speed": (["replay", "s", "--profile", "f", "--to-bus"], "speed", lambda v: math.isfinite(v) and v > 0),
    "--hold": (["demo"], "hold", lambda v: math.isfinite(v) and v >= 0),
    "--port": (["demo"], "port", lambda v: isinstance(v, int) and 1 <= v <= 65535),
    "--jobs": (["sweep", "accumulator"], "jobs", lambda v: isinstance(v, int) and v >= 1),
}


@SETTINGS
@given(opt=st.sampled_from(sorted(NUMERIC)),
       value=st.one_of(numbers, st.text(max_size=10).filter(lambda s: not s.startswith("-") or s[1:2].isdigit())))
def test_cli_numbers_are_valid_or_one_line(capsys, opt, value):
    prefix, attr, ok = NUMERIC[opt]
    try:
        args = build_parser().parse_args(prefix + [f"{opt}={value}"])
    except SystemExit as e:
        assert e.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("hil: ") and opt in err[0], err
        return
    assert ok(getattr(args, attr)), (opt, value, getattr(args, attr))

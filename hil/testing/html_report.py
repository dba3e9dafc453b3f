"""The HTML report of an ECU test, written for every test on a bench, passed or failed.

One self-contained page (``report.html`` beside the run's ``run.mcap``; the plots inline as
base64 PNG) that a person reads without the bench:

- the test, its outcome and its description (a scenario's ``description:``, a Python
  test's docstring), the failure text;
- each check the test made (``bench.checks``, booked by the bench's assertions and a
  scenario's event expectations): what it expected and what was measured, in display units
  (hil.testing.display), "a reaction of 51 ms against 100 ms allowed"; a failed one marked
  (class ``check fail``, red, "FAILED");
- a plot of each signal the test asserted on or read, in its display unit, with the
  expected bands and windows drawn, the failing sample marked, the changes the test made
  (faults, sets, a silenced ECU) and the bridge's events as markers;
- the faulted channels, the changes and the events as tables;
- the ECU's frame timing from the bench's summary (``bridge.json``: its ``ecu_frames``, one
  row per frame, hil.runtime.ecu_frames); a bench whose summary holds none says so.

:func:`properties` gives the same figures as JUnit properties (``--junitxml``
``<property>``): ``hil_report``, and per check ``hil_check_N`` (verdict, expected,
measured) with ``hil_check_N_measured`` and ``hil_check_N_allowed`` (the figure measured and
the limit: a delay in ms, a time in s) where it has them, and
``hil_frame_NAME`` per ECU frame.

The module reads the bench by its attributes only (hil.testing.bench.HilBench) and imports
matplotlib when it draws (a heavy import, needed only for a report).
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
from pathlib import Path

import numpy as np

from hil.errors import HilError

REPORT_NAME = "report.html"
INDEX_NAME = "hil-reports.html"
# the per-frame timing of the bench's summary: columns shown first, in this order (the rest
# of a frame's keys follow)
TIMING_COLUMNS = ("cycle_ms", "frames", "interval_mean_ms", "interval_min_ms",
                  "interval_max_ms", "jitter_p50_ms", "jitter_p99_ms", "jitter_max_ms",
                  "missed", "bursts", "unreadable")
MAX_EVENTS = 300

CSS = """
body{font-family:sans-serif;margin:1.5em;max-width:1100px;color:#222}
h1{font-size:1.4em}h2{font-size:1.15em;margin-top:1.6em;border-bottom:1px solid #ccc}
.outcome{display:inline-block;padding:.2em .7em;border-radius:4px;font-weight:bold;color:#fff}
.outcome.passed{background:#2a7d2a}.outcome.failed,.outcome.error{background:#c0262d}
.outcome.skipped{background:#888}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:.25em .5em;
text-align:left;vertical-align:top;font-size:.92em}th{background:#f2f2f2}
tr.check.pass td.verdict{color:#2a7d2a;font-weight:bold}
tr.check.fail{background:#fde8e8}tr.check.fail td.verdict{color:#c0262d;font-weight:bold}
pre{background:#f7f7f7;padding:.6em;overflow-x:auto;font-size:.85em;white-space:pre-wrap}
.plot img{display:block;margin:.4em 0 1.2em 0;max-width:100%}
.none{color:#666;font-style:italic}
"""


def _e(x) -> str:
    return html.escape(str(x), quote=True)


def collect(bench) -> None:
    """While the bench runs: fetch the history of each signal the test read (``read``) and
    that the report does not hold yet, for its plot."""
    if getattr(bench, "client", None) is None or getattr(bench, "_closed", False):
        return
    for name in list(getattr(bench, "read_names", ())):
        if name in bench.asserted or name in bench.seen or name in ("k", "t"):
            continue
        try:
            bench.history(name)
        except HilError:
            continue            # not a recorded signal (a value of read only): nothing to plot


def signals(bench, names=None) -> dict:
    """The signals to plot: those asserted on, then those fetched or read, then ``names``."""
    sigs = dict(bench.asserted)
    for n, s in getattr(bench, "seen", {}).items():
        sigs.setdefault(n, s)
    for n in names or ():
        if n not in sigs:
            try:
                sigs[n] = bench.history(n)
            except HilError:
                pass
    return sigs


def _events(bench) -> list[dict]:
    try:
        return [e for e in bench.events() if e.get("kind") != "control"]
    except (OSError, ValueError):
        return []


def _figure(bench, name, sig, checks, events, figsize=(8.5, 2.8)):
    import matplotlib            # heavy: only when a report draws
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    d = bench.display
    fig, ax = plt.subplots(figsize=figsize)
    _draw(ax, bench, name, sig, checks, events, d)
    ax.set_xlabel("simulated time [s]")
    fig.tight_layout()
    return fig, plt


def _draw(ax, bench, name, sig, checks, events, d) -> None:
    t = np.asarray(sig.t, dtype=float)
    v = np.asarray(d.value(name, np.asarray(sig.v, dtype=float)), dtype=float)
    ax.plot(t, v, lw=1, color="#1f5fa8", label=name)
    t_lo = float(t[0]) if len(t) else 0.0
    t_hi = float(t[-1]) if len(t) else 1.0
    failed = False
    for c in checks:
        col = "#2a7d2a" if c["ok"] else "#c0262d"
        failed |= not c["ok"]
        w0, w1 = (c.get("window") or (None, None))
        w0 = t_lo if w0 is None else w0
        w1 = t_hi if w1 is None else w1
        band = c.get("band")
        if band is not None:
            lo, hi = d.value(name, band[0]), d.value(name, band[1])
            ax.fill_between([w0, w1], [lo, lo], [hi, hi], color="#2a7d2a", alpha=0.18, lw=0,
                            label=f"expected ({c['kind']})")
            ax.plot([w0, w1, w1, w0, w0], [lo, lo, hi, hi, lo], color="#2a7d2a", lw=0.8)
        else:
            ax.axvspan(w0, w1, color="#2a7d2a", alpha=0.12, lw=0,
                       label=f"expected window ({c['kind']})")
        if c["kind"] == "reach":
            ax.axvline(w1, color="#2a7d2a", lw=1, ls="-")
        if c.get("level") is not None:
            lv = d.value(name, c["level"])
            ax.plot([w0, w1], [lv, lv], color="#2a7d2a", lw=1.5, ls="--")
        at = c.get("at")
        if at is not None and len(t):
            i = int(np.clip(np.searchsorted(t, at - 1e-9), 0, len(t) - 1))
            ax.plot([t[i]], [v[i]], marker="x" if not c["ok"] else "o", ms=9, mew=2, color=col,
                    ls="none")
    for ch in bench.changes:
        ax.axvline(ch["t"], color="#c0262d", lw=0.9, ls="--")
        ax.annotate(ch["label"], (ch["t"], 0.98), xycoords=("data", "axes fraction"),
                    fontsize=7, color="#c0262d", rotation=90, va="top", ha="right")
    for e in events:
        if "t" in e:
            ax.axvline(e["t"], color="#e08a00", lw=0.9, ls=":")
            ax.annotate(e["kind"], (e["t"], 0.02), xycoords=("data", "axes fraction"),
                        fontsize=7, color="#b06a00", rotation=90, va="bottom", ha="left")
    ax.set_ylabel(d.label(name))
    ax.set_title(name + ("  (failed)" if failed else ""), fontsize=9,
                 color="#c0262d" if failed else "#222")
    ax.grid(True, lw=0.3)


def _png(fig, plt) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return buf.getvalue()


def plot_png(bench, path, names=None) -> Path | None:
    """One PNG of the plotted signals (:func:`signals`), stacked, in display units with the
    expected bands and the markers; None when there is nothing to plot."""
    sigs = signals(bench, names)
    if not sigs:
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    events = _events(bench)
    fig, axes = plt.subplots(len(sigs), 1, figsize=(8, 2.4 * len(sigs)), sharex=True,
                             squeeze=False)
    for ax, (n, s) in zip(axes[:, 0], sigs.items()):
        _draw(ax, bench, n, s, [c for c in bench.checks if c.get("signal") == n], events,
              bench.display)
    axes[-1, 0].set_xlabel("simulated time [s]")
    fig.tight_layout()
    path = Path(path)
    path.write_bytes(_png(fig, plt))
    return path


def bench_summary(bench) -> dict:
    """The bench's summary (``bridge.json``, written when the bridge stopped); {} before."""
    try:
        return json.loads(Path(bench.summary_path).read_text())
    except (OSError, ValueError):
        return {}


def frame_timing(summary: dict) -> tuple[list[str], list[tuple[str, dict]]] | None:
    """The per-frame timing a bench's summary holds (``ecu_frames``: frame -> figures,
    hil.runtime.ecu_frames) as (columns, rows); None when it holds none."""
    frames = summary.get("ecu_frames")
    if not isinstance(frames, dict) or not frames:
        return None
    rows = [(str(n), t) for n, t in frames.items() if isinstance(t, dict)]
    keys = {k for _n, t in rows for k, v in t.items() if not isinstance(v, (dict, list))}
    cols = [k for k in TIMING_COLUMNS if k in keys] + sorted(keys - set(TIMING_COLUMNS))
    return cols, rows


def _num(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else str(v)
    return str(v)


def _check_line(c: dict) -> str:
    return (f"{'PASS' if c['ok'] else 'FAIL'}: {c['expected']}: {c['measured']}"
            + (f" ({c['where']})" if c.get("where") else ""))


def properties(bench, report: Path | None) -> list[tuple[str, str]]:
    """The report's figures as JUnit properties (see the module text)."""
    out = []
    if report is not None:
        out.append(("hil_report", str(report)))
    for c in bench.checks:
        key = f"hil_check_{c['n']}"
        out.append((key, _check_line(c)))
        unit = c.get("unit") or ""
        for fig, suffix in (("value", "measured"), ("allowed", "allowed")):
            if isinstance(c.get(fig), (int, float)):
                out.append((f"{key}_{suffix}", f"{c[fig]:.6g} {unit}".strip()))
    ft = frame_timing(bench_summary(bench))
    if ft is not None:
        cols, rows = ft
        for n, t in rows:
            out.append((f"hil_frame_{n}", ", ".join(f"{k} {_num(t[k])}" for k in cols if k in t)))
    return out


def _table(head, rows, cls=None) -> str:
    h = "".join(f"<th>{_e(x)}</th>" for x in head)
    body = []
    for r in rows:
        attrs = ""
        if isinstance(r, tuple) and len(r) == 2 and isinstance(r[0], dict):
            attrs, r = " ".join(f'{k}="{_e(v)}"' for k, v in r[0].items()), r[1]
            attrs = " " + attrs
        body.append(f"<tr{attrs}>" + "".join(f"<td>{x}</td>" for x in r) + "</tr>")
    return f"<table{f' class={cls!r}' if cls else ''}><tr>{h}</tr>{''.join(body)}</table>"


def write(bench, path=None, *, title: str, nodeid: str = "", outcome: str = "passed",
          error: str = "", description: str = "") -> Path:
    """Write the report of ``bench`` (see the module text) to ``path`` (default:
    ``report.html`` beside the run's MCAP log); its path."""
    path = Path(path) if path is not None else Path(bench.out) / REPORT_NAME
    d = bench.display
    events = _events(bench)
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{_e(title)}</title>"
             f"<style>{CSS}</style></head><body>",
             f"<h1 id='title'>{_e(title)}</h1>",
             f"<p><span id='outcome' class='outcome {_e(outcome)}'>{_e(outcome.upper())}</span>"
             f" &nbsp;{_e(nodeid)}</p>"]
    spec = bench.spec
    parts.append(_table(("profile", "mode", "ECU", "simulated time", "MCAP log"),
                        [(_e(bench.profile.name), _e(spec.mode), _e(spec.ecu),
                          f"{bench.t:.3f} s", _e(bench.log_path))]))
    parts.append("<h2>Description</h2>")
    parts.append(f"<p id='description'>{_e(description)}</p>" if description
                 else "<p id='description' class='none'>no description (a scenario's "
                      "<code>description:</code>, a test's docstring)</p>")
    if error:
        parts.append(f"<h2>Failure</h2><pre id='failure'>{_e(error)}</pre>")

    parts.append("<h2>Expectations</h2>")
    if bench.checks:
        rows = []
        for c in bench.checks:
            cls = "check " + ("pass" if c["ok"] else "fail")
            rows.append(({"class": cls, "id": f"check-{c['n']}"},
                         (str(c["n"]), f"<span class='verdict'>{'passed' if c['ok'] else 'FAILED'}"
                          "</span>", _e(c["expected"]), _e(c["measured"]),
                          _e(c.get("where") or ""))))
        # the verdict cell carries the class the page styles
        t = _table(("#", "verdict", "expected", "measured", "where"), rows, "checks")
        parts.append(t.replace("<td><span class='verdict'>", "<td class='verdict'><span>"))
    else:
        parts.append("<p class='none'>the test made no check on the bench</p>")

    faults = [c for c in bench.changes if c["op"] == "fault"]
    parts.append("<h2>Faulted channels</h2>")
    if faults:
        parts.append(_table(("t [s]", "channel", "fault", "value"),
                            [(f"{c['t']:.3f}", _e(c.get("channel")), _e(c.get("kind")),
                              _e(c.get("value") if c.get("value") is not None else ""))
                             for c in faults], "faults"))
    else:
        parts.append("<p class='none'>no channel was faulted</p>")

    parts.append("<h2>Plots</h2><div class='plot' id='plots'>")
    sigs = signals(bench)
    if not sigs:
        parts.append("<p class='none'>no signal was asserted on or read</p>")
    for n, s in sigs.items():
        fig, plt = _figure(bench, n, s, [c for c in bench.checks if c.get("signal") == n],
                           events)
        b64 = base64.b64encode(_png(fig, plt)).decode()
        parts.append(f"<img class='signal-plot' alt='{_e(n)}' data-signal='{_e(n)}' "
                     f"src='data:image/png;base64,{b64}'>")
    parts.append("</div>")

    parts.append("<h2>Changes the test made</h2>")
    parts.append(_table(("t [s]", "change"), [(f"{c['t']:.3f}", _e(c["label"]))
                                               for c in bench.changes], "changes")
                 if bench.changes else "<p class='none'>none</p>")
    parts.append("<h2>Events of the bench</h2>")
    if events:
        rows = []
        for e in events[:MAX_EVENTS]:
            rest = {k: v for k, v in e.items() if k not in ("t", "kind", "k")}
            rows.append((_e(f"{e['t']:.3f}" if isinstance(e.get("t"), (int, float)) else ""),
                         _e(e.get("kind")), _e(json.dumps(rest, default=str)[:300])))
        parts.append(_table(("t [s]", "event", "details"), rows, "events"))
        if len(events) > MAX_EVENTS:
            parts.append(f"<p>... {len(events) - MAX_EVENTS} more in {_e(bench.events_path)}</p>")
    else:
        parts.append("<p class='none'>none</p>")

    parts.append("<h2 id='timing'>ECU frame timing</h2>")
    ft = frame_timing(bench_summary(bench))
    if ft is None:
        parts.append("<p id='timing-none' class='none'>the bench's summary holds no per-frame "
                     "timing of the ECU's frames</p>")
    else:
        cols, rows = ft
        parts.append(_table(["frame"] + cols, [[_e(n)] + [_e(_num(t.get(k, ""))) for k in cols]
                                               for n, t in rows], "timing"))
    units = {n: d.unit(n) for n in sigs}
    parts.append("<h2>Units</h2><p>" + _e(", ".join(f"{n} in {u}" for n, u in units.items() if u)
                                          or "as recorded") + "</p>")
    parts.append("</body></html>")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text("\n".join(parts), encoding="utf-8")
    os.replace(tmp, path)
    return path


def write_index(path, entries) -> Path:
    """A page listing each test's report: ``entries`` of (nodeid, outcome, report path)."""
    path = Path(path)
    rows = [({"class": f"check {'fail' if o in ('failed', 'error') else 'pass'}"},
             (_e(n), f"<span class='verdict'>{_e(o)}</span>",
              f"<a href='{_e(Path(p).as_uri())}'>{_e(p)}</a>")) for n, o, p in entries]
    path.write_text(f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>hil reports"
                    f"</title><style>{CSS}</style></head><body><h1>ECU test reports</h1>"
                    + _table(("test", "outcome", "report"), rows) + "</body></html>",
                    encoding="utf-8")
    return path

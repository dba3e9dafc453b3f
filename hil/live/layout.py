"""The Foxglove layout of the live view (``hil/live/foxglove-layout.json``), built with
foxglove-sdk's layout classes and written in the format of the layout files the Foxglove
app and Lichtblick export and import (:func:`to_app_layout`): import it once in Foxglove (Layouts, Import from file) and
connect to ``ws://HOST:8765`` (``hil run --live``).

Panels, for the forklift (the demo's rig): p_pump and p_cyl against the pump speed command
(the ECU's ``FL_Cmd.speed_ref``, right axis); x_fork against the lowering valve command
(``FL_Cmd.valve_open``); the bench state (running or safe) over time and its last record
(counters, active faults); the event log (``/log``, foxglove.Log); the parameters (faults).
The plots read the plant's true values (``/plant/state``); the transducer values the ECU
receives, faults included, are ``/can/signals/FL_Sensors``.

``python -m hil.live.layout`` writes the file (``-o PATH``, default the packaged one).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from foxglove import layouts as fl

LAYOUT_FILE = Path(__file__).resolve().parent / "foxglove-layout.json"
CMD = "/can/signals/FL_Cmd"          # the forklift's command frame (profiles/forklift.dbc)


def _series(path: str, label: str, color: str, right: bool = False, step: bool = False):
    return fl.PlotSeries(value=path, label=label, color=color, enabled=True,
                         timestamp_method="receiveTime", use_right_y_axis=right or None,
                         line_interpolation="step" if step else None)


def build() -> fl.Layout:
    pressures = fl.PlotPanel(title="p_pump, p_cyl [Pa] and the speed command [rad/s]", config=fl.PlotConfig(
        paths=[_series("/plant/state.channels.p_pump", "p_pump [Pa]", "#1f77b4"),
               _series("/plant/state.channels.p_cyl", "p_cyl [Pa]", "#d62728"),
               _series(f"{CMD}.speed_ref", "speed_ref command [rad/s]", "#7f7f7f", right=True)],
        right_y_axis=fl.PlotRightAxis(label="rad/s"), y_axis_label="Pa",
        show_legend=True, legend_display="top", following_view_width=30, time_window_mode="sliding"))
    fork = fl.PlotPanel(title="x_fork [m] and the valve command", config=fl.PlotConfig(
        paths=[_series("/plant/state.channels.x_fork", "x_fork [m]", "#2ca02c"),
               _series(f"{CMD}.valve_open", "valve_open command [-]", "#7f7f7f", right=True, step=True)],
        right_y_axis=fl.PlotRightAxis(label="-", min=-0.1, max=1.1), y_axis_label="m",
        show_legend=True, legend_display="top", following_view_width=30, time_window_mode="sliding"))
    state = fl.StateTransitionsPanel(title="bench state", config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value="/bench/state.state", label="state",
                                         timestamp_method="receiveTime")],
        x_axis_range=30, time_window_mode="sliding", show_legend=True))
    summary = fl.RawMessagesPanel(title="bench summary", config=fl.RawMessagesConfig(
        topic_path="/bench/state", expansion="all"))
    log = fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render="/log", show_name=True,
                                                            show_level=True, show_time=True))
    params = fl.ParametersPanel(title="faults and parameters")

    def item(content, p=1.0):
        return fl.SplitItem(proportion=p, content=content)
    left = fl.SplitContainer(direction="column", items=[item(pressures), item(fork), item(state, 0.4)])
    right = fl.SplitContainer(direction="column", items=[item(summary), item(log), item(params)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[item(left, 2.0), item(right)]))


# the app's panel type ids where they differ from the SDK's names (the Log panel is "RosOut"
# in the layout files Foxglove and Lichtblick export and import)
APP_PANEL_TYPE = {"Log": "RosOut"}


def to_app_layout(sdk: dict) -> dict:
    """The SDK's layout (``Layout.to_json()``: n-ary splits of panels) as the layout file
    Foxglove and Lichtblick import: ``configById`` (each panel's config under an id
    ``TYPE!N``, its title as ``foxglovePanelTitle``) and ``layout``, a binary tree of splits
    (``first``, ``second``, ``direction``, ``splitPercentage``)."""
    config_by_id: dict[str, dict] = {}

    def node(n: dict):
        if n["type"] == "panel":
            kind = APP_PANEL_TYPE.get(n["panelType"], n["panelType"])
            pid = f"{kind}!{len(config_by_id) + 1}"
            cfg = dict(n.get("config") or {})
            if n.get("title"):
                cfg["foxglovePanelTitle"] = n["title"]
            config_by_id[pid] = cfg
            return pid
        if n["type"] != "split":
            raise ValueError(f"layout: {n['type']} containers are not converted")
        items = n["items"]

        def split(rest):
            if len(rest) == 1:
                return node(rest[0]["content"])
            total = sum(i["proportion"] for i in rest)
            return {"direction": n["direction"], "first": node(rest[0]["content"]),
                    "second": split(rest[1:]),
                    "splitPercentage": round(100.0 * rest[0]["proportion"] / total, 2)}
        return split(items)
    tree = node(sdk["content"])
    return {"configById": config_by_id, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1}, "layout": tree}


def layout_json() -> str:
    """The layout as the file holds it (stable key order, one trailing newline)."""
    app = to_app_layout(json.loads(build().to_json()))
    return json.dumps(app, indent=2, sort_keys=True) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="write the Foxglove layout of the live view")
    ap.add_argument("-o", "--output", default=str(LAYOUT_FILE))
    a = ap.parse_args(argv)
    Path(a.output).write_text(layout_json())
    print(a.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

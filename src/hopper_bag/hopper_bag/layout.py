"""The Foxglove layout for the hopper (``docs/foxglove-layout.json``), built with the
``foxglove-sdk`` layout types: the leg in 3D from ``/hopper/markers``, and plots of body height,
actuator length, torque commanded and applied, the phase, and each hop's energy. Every plot
uses the messages' header stamps (sample time), so a bag and a live lockstep run plot alike.

    python -m hopper_bag.layout > docs/foxglove-layout.json
"""

from __future__ import annotations

import json

import foxglove.layouts as fl

# (panel title, [(topic.field, label)]) of the plots; test_layout checks every field exists
PLOTS = [
    ("Body height and actuator length [m]", [("/hopper/sensors.body_height", "body z"),
                                             ("/hopper/state.body_height", "estimated z"),
                                             ("/hopper/sensors.actuator_length", "nut p")]),
    ("Torque [Nm]", [("/hopper/sensors.commanded_torque", "commanded"),
                     ("/hopper/sensors.motor_torque", "applied")]),
    ("Energy added per hop [J]", [("/hopper/hop_summary.motor_energy", "motor energy")]),
]
PHASE = ("/hopper/state.phase", "phase (0 flight, 1 stance)")


def _plot(title: str, series: list[tuple[str, str]]) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(show_legend=True, paths=[
        fl.PlotSeries(value=path, label=label, timestamp_method="headerStamp")
        for path, label in series]))


def layout() -> fl.Layout:
    leg = fl.ThreeDeePanel(title="The leg", config=fl.ThreeDeeConfig(
        fixed_frame="world", follow_tf="world",
        topics={"/hopper/markers": fl.BaseRendererRosMarkerTopicSettings(visible=True)}))
    phase = fl.StateTransitionsPanel(title="Phase", config=fl.StateTransitionsConfig(paths=[
        fl.StateTransitionsSeries(value=PHASE[0], label=PHASE[1],
                                  timestamp_method="headerStamp")]))
    plots = [_plot(title, series) for title, series in PLOTS]
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1, content=leg),
        fl.SplitItem(proportion=1.4, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=1, content=plots[0]),
            fl.SplitItem(proportion=1, content=plots[1]),
            fl.SplitItem(proportion=0.5, content=phase),
            fl.SplitItem(proportion=1, content=plots[2])]))]))


def layout_json() -> str:
    """The layout as the committed file holds it (indented, one trailing newline)."""
    return json.dumps(json.loads(layout().to_json()), indent=2, sort_keys=True) + "\n"


if __name__ == "__main__":
    print(layout_json(), end="")

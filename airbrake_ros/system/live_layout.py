"""The bench's Foxglove layout: one view for the live bench and for its bags.

``airbrake live`` serves the bench's topics under their resolved names with their ROS
schemas, as the bags hold them, so the same layout opens both: the reference and the
chamber pressure, the valve command and the solenoid duties, the controller's status,
the valve side's owner and arming, and the diagnostics. The shipped file,
``config/foxglove/airbrake_bench.json``, is :func:`bench_layout` of the root namespace
(``airbrake live --write-layout`` writes one for another namespace).
"""

from __future__ import annotations

from pathlib import Path

from airbrake_ros.interface import topics

SHIPPED = Path("foxglove") / "airbrake_bench.json"   # under config/


def bench_layout(namespace: str = "/"):
    """The layout (a ``foxglove.layouts.Layout``) of the bench in ``namespace``."""
    import foxglove.layouts as fl  # the SDK only where a layout is made

    def name(topic: str) -> str:
        return topics.resolve(topic, namespace)

    def series(topic: str, field: str, label: str) -> fl.PlotSeries:
        return fl.PlotSeries(value=f"{name(topic)}.{field}", label=label)

    def plot(title: str, paths: list) -> fl.PlotPanel:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=paths))

    pressures = plot("pressure (Pa absolute)", [
        series(topics.REFERENCE_PRESSURE, "fluid_pressure", "reference"),
        series(topics.CHAMBER_PRESSURE, "fluid_pressure", "chamber"),
        series(topics.SUPPLY_PRESSURE, "fluid_pressure", "supply")])
    command = plot("valve command", [
        series(topics.VALVE_COMMAND, "u", "u"),
        series(topics.VALVE_COMMAND, "supply_duty", "supply solenoid duty"),
        series(topics.VALVE_COMMAND, "exhaust_duty", "exhaust solenoid duty")])
    status = fl.StateTransitionsPanel(title="controller and valve side", config=(
        fl.StateTransitionsConfig(paths=[
            fl.StateTransitionsSeries(value=f"{name(topics.CONTROLLER_STATUS)}.status",
                                      label="controller status"),
            fl.StateTransitionsSeries(value=f"{name(topics.VALVE_OWNER)}.armed",
                                      label="valve side armed")])))
    diagnostics = fl.DiagnosticsSummaryPanel(title="diagnostics", config=(
        fl.DiagnosticsSummaryConfig(topic_to_render=name(topics.DIAGNOSTICS),
                                    sort_by_level=True)))

    def column(*panels, proportions) -> fl.SplitContainer:
        return fl.SplitContainer(direction="column", items=[
            fl.SplitItem(content=p, proportion=w) for p, w in zip(panels, proportions)])

    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=column(pressures, command, proportions=(3, 2))),
        fl.SplitItem(proportion=1, content=column(status, diagnostics,
                                                  proportions=(1, 2)))]))


def layout_json(namespace: str = "/") -> str:
    """The layout as the file Foxglove imports (``Layouts`` → ``Import from file``)."""
    import json
    return json.dumps(json.loads(bench_layout(namespace).to_json()), indent=2) + "\n"

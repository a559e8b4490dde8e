"""``reference_generator``: publishes the reference pressure of a scenario.

The scenario (holds, ramps, sine segments or a CSV profile) is a parameter file, see
``config/scenarios/``; the profile itself is :class:`airbrake_ros.core.reference.ReferenceProfile`.
Under ``use_sim_time`` it answers every ``/clock`` tick with the reference at that time
(stamped with it), which the lockstep bench needs to be deterministic, and with it the
reference one ``lockstep_lead_s`` (a control period) later: the scenario is scripted, so
the controllers find the next sample's reference waiting when the sample comes, and this
node's hop is off the loop's critical path (issue 14, doc/performance.md; they take the
reference of the sample's own stamp). Otherwise a wall timer publishes every
``publish_period_s``. Scenario time is the clock time minus
``scenario_start_time_s`` (sim time), or the time since the start (wall: at once, or when
``~/start`` is called with ``autostart`` false).

With every reference sample it publishes the profile's preview over the next
``preview_samples`` samples (``ReferencePreview``, stamped like the sample: the reference
trajectory of paper Eq. 9 that the gain-scheduled MPC tracks); bench profiles are
scripted, so the future of the reference is known.
"""

from __future__ import annotations

from dataclasses import dataclass

from airbrake_msgs.msg import ReferencePreview
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from airbrake_ros.core.parameters import param
from airbrake_ros.core.reference import ReferenceProfile, ScenarioParameters, preview_times
from airbrake_ros.core.units import AtmosphereParameters
from airbrake_ros.interface import topics
from airbrake_ros.ros import params as ros_params
from airbrake_ros.ros import stamps
from airbrake_ros.ros.executor import run
from airbrake_ros.ros.qos import CLOCK_QOS, CONTROL_QOS


@dataclass(frozen=True)
class ReferenceSettings(AtmosphereParameters):
    """``atmospheric_pressure_pa`` turns the profile's gauge pressure into the absolute
    pressure of the topic."""

    publish_period_s: float = param(0.01, "wall-clock mode: publication period",
                                    low=0.001, high=10.0)
    scenario_start_time_s: float = param(0.0, "sim-time mode: clock time of scenario "
                                         "time 0", low=0.0)
    autostart: bool = param(True, "wall-clock mode: start the scenario at once; false = "
                            "hold its initial value until the ~/start service is called")
    preview_samples: int = param(
        30, "samples of the reference preview published with every reference sample",
        low=0, high=10000)
    preview_period_s: float = param(
        0.01, "spacing of the preview's samples (the controllers' sample time)",
        low=0.0001, high=10.0)
    lockstep_lead_s: float = param(
        0.01, "sim time: with the reference of each /clock tick, also publish the one "
        "this much later (one control period: the controllers find the next sample's "
        "reference waiting, which takes this node off the loop's critical path; "
        "doc/performance.md); 0 = the tick's alone", low=0.0, high=1.0)
    scale: float = param(1.0, "factor on the profile's gauge pressures (0.5: the scenario "
                         "at half its pressures); changeable while running", low=0.0,
                         high=2.0)


class ReferenceGeneratorNode(Node):
    def __init__(self, **node_options):
        super().__init__("reference_generator", **node_options)
        self.settings = ros_params.declare(self, ReferenceSettings, dynamic=("scale",),
                                           on_change=self._on_settings)
        scenario = ros_params.declare(self, ScenarioParameters)
        ros_params.reject_unknown_overrides(self)
        try:
            self.profile = ReferenceProfile.from_parameters(scenario)
        except (OSError, ValueError) as exc:
            from airbrake_ros.core.parameters import ParameterError
            raise ParameterError("csv_profile_path", str(exc)) from None
        self._pub = self.create_publisher(FluidPressure, topics.REFERENCE_PRESSURE,
                                          CONTROL_QOS)
        self._pub_preview = self.create_publisher(ReferencePreview, topics.REFERENCE_PREVIEW,
                                                  CONTROL_QOS)
        self._start_ns = None
        self._ahead_ns = -1     # sim time: the stamp published ahead at the last tick
        if self.get_parameter("use_sim_time").value:
            self.create_subscription(Clock, topics.CLOCK, self._on_clock, CLOCK_QOS)
        else:
            self._started = self.settings.autostart
            self.create_service(Trigger, "~/start", self._on_start)
            self.create_timer(self.settings.publish_period_s, self._on_timer)
        self.get_logger().info(
            f"reference profile of {self.profile.duration_s:.2f} s ready")

    def _on_settings(self, settings: ReferenceSettings) -> None:
        self.settings = settings
        self.get_logger().info(f"reference scale {settings.scale}")

    def _publish(self, stamp_ns: int, scenario_t_s: float, *, moving: bool = True) -> None:
        atm, scale = self.settings.atmospheric_pressure_pa, self.settings.scale
        value = scale * self.profile(scenario_t_s) + atm
        stamp = stamps.to_time_msg(stamp_ns)
        period = self.settings.preview_period_s
        times = preview_times(scenario_t_s, period, self.settings.preview_samples)
        # the reference first: a PID waits for it alone, the preview only an estimator
        self._pub.publish(FluidPressure(
            header=Header(stamp=stamp, frame_id="reference"),
            fluid_pressure=value, variance=0.0))
        self._pub_preview.publish(ReferencePreview(
            header=Header(stamp=stamp, frame_id="reference"), period_s=period,
            pressure_pa=[scale * self.profile(t) + atm if moving else value
                         for t in times]))

    def _on_clock(self, msg: Clock) -> None:
        t_ns = stamps.stamp_ns(msg.clock)
        start_s = self.settings.scenario_start_time_s
        if t_ns != self._ahead_ns:     # not published ahead: the first, a repeated or a
            self._publish(t_ns, t_ns * 1e-9 - start_s)    # skipped tick
        lead_ns = round(self.settings.lockstep_lead_s * 1e9)
        if lead_ns > 0:
            self._ahead_ns = t_ns + lead_ns
            self._publish(self._ahead_ns, self._ahead_ns * 1e-9 - start_s)

    def _on_start(self, request, response):
        self._started = True
        response.success = True
        response.message = "scenario started"
        return response

    def _on_timer(self) -> None:
        now = self.get_clock().now().nanoseconds
        if not self._started:
            # the initial value (and no future yet), so that controllers can start
            self._publish(now, 0.0, moving=False)
            return
        if self._start_ns is None:
            self._start_ns = now
        self._publish(now, (now - self._start_ns) * 1e-9)


def main(args=None) -> int:
    return run(ReferenceGeneratorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())

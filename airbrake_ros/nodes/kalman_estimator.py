"""``kalman_estimator``: the Kalman estimator of the gain-scheduled controller (Eq. 16-18).

Per pressure sample it publishes a ``StateEstimate`` stamped like the sample. The design is
the parameter files' ``design`` (:mod:`airbrake_ros.core.control.designs`):

* ``pilot_relay`` (default): the extended Kalman filter of pilot pressure, chamber
  pressure and drift (:class:`~airbrake_ros.core.control.pilot_kalman.PilotRelayEstimator`);
  ``state`` is (pilot, chamber, drift, supply opening, exhaust opening), ``weights`` the
  relay-chamber table's interpolation weights at the estimated chamber pressure (its
  scheduling variable, ``operating_point_pa``), and ``reference_preview_pa`` the reference
  generator's preview of the sample, which the MPC tracks (the estimate carries it so that
  the MPC gets state and preview of one sample in one message). The pilot stage is rebuilt
  when the measured supply pressure differs from the one it was built for;
* ``second_order``: one filter per design point
  (:class:`~airbrake_ros.core.control.scheduling.EstimatorBank`), all running at every
  sample so that switching is bumpless; ``state`` is the concatenation of every filter's
  MPC state ([delta x; y - y_op]), ``weights`` the blending weights of the scheduling
  variable (the reference by default), ``operating_point_pa`` that variable, and the
  blended predicted output and innovation.

The command applied after sample k (``ValveCommand`` stamped t_k) is the estimator's input
for the time update to k + 1: the duties the solenoids realise (0 inside the PWM dead
band), not u. Under ``use_sim_time`` the node waits for that command before it treats
sample k + 1 (and for the reference, and the preview, of the sample's stamp), so a
lockstep run is deterministic; in wall-clock mode a missing command is replaced by the
last one. A sample published again (the lockstep simulator's answer to a lost message) is
answered again with the estimate already published for it, so that the loop never waits
for ever.

A managed node (:mod:`airbrake_ros.ros.managed`): configure loads the designs and builds
the filters; an inactive estimator publishes nothing and starts again at the next
measurement when activated.
"""

from __future__ import annotations

import math

from airbrake_msgs.msg import ReferencePreview, StateEstimate, ValveCommand
from sensor_msgs.msg import FluidPressure

from airbrake_ros.core.control.pilot_kalman import PilotRelayEstimator
from airbrake_ros.core.control.scheduling import EstimatorBank
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.interface import topics
from airbrake_ros.ros import diagnostics, stamps
from airbrake_ros.ros import params as ros_params
from airbrake_ros.ros.control_loop import ControlLoopSettings
from airbrake_ros.ros.executor import run
from airbrake_ros.ros.gain_scheduling import declare_designs
from airbrake_ros.ros.managed import ManagedNode
from airbrake_ros.ros.qos import CONTROL_QOS


class KalmanEstimatorNode(ManagedNode):
    def __init__(self, **node_options):
        super().__init__("kalman_estimator", **node_options)
        self._loop = self.declare_set(ControlLoopSettings)
        self._load_designs = declare_designs(self, on_filter_tuning=self._on_filter_tuning,
                                             declare_set=self.declare_set)
        ros_params.reject_unknown_overrides(self)

    def configure(self) -> None:
        """The filters from the parameters as they are now; the estimate is a lifecycle
        publisher (an inactive estimator publishes nothing)."""
        self.loop = self._loop.value
        self.declared = self._load_designs()
        self.pilot_relay = self.declared.pilot_relay
        if self.pilot_relay:
            stage, chamber = self.declared.pilot_relay_models()
            self.estimator = PilotRelayEstimator(
                stage, chamber, self.declared.pilot_kalman,
                command_delay_s=self.declared.settings.command_delay_s)
            self._weights = tuple(chamber.weights(0.0))
            what = (f"pilot-relay estimator, {len(chamber.points)} relay-chamber design "
                    "points")
        else:
            designs = self.declared.designs
            self.bank = EstimatorBank(designs, self.declared.scheduling)
            self._weights = (1.0,) + (0.0,) * (len(designs) - 1)
            what = f"{len(designs)} Kalman filters at {[d.point_bar for d in designs]} bar"
        self._sync = self.loop.synchronize_reference == "always" or (
            self.loop.synchronize_reference == "auto"
            and self.get_parameter("use_sim_time").value)
        self._pub = self.create_lifecycle_publisher(StateEstimate, topics.STATE_ESTIMATE,
                                                    CONTROL_QOS)
        self.create_subscription(FluidPressure, topics.CHAMBER_PRESSURE, self._on_pressure,
                                 CONTROL_QOS)
        self.create_subscription(FluidPressure, topics.REFERENCE_PRESSURE,
                                 self._on_reference, CONTROL_QOS)
        self.create_subscription(ValveCommand, topics.VALVE_COMMAND, self._on_command,
                                 CONTROL_QOS)
        if self.pilot_relay:
            self.create_subscription(ReferencePreview, topics.REFERENCE_PREVIEW,
                                     self._on_preview, CONTROL_QOS)
            self.create_subscription(FluidPressure, topics.SUPPLY_PRESSURE, self._on_supply,
                                     CONTROL_QOS)
        self.diagnostics = diagnostics.Diagnostics(self)
        self.create_timer(self.loop.diagnostics_period_s, self._publish_diagnostics,
                          clock=stamps.steady_clock())
        # by stamp: the reference generator publishes the next sample's ahead
        self._references = stamps.StampedInbox()
        self._previews = stamps.StampedInbox()
        self._reference: FluidPressure | None = None      # those of the sample estimated
        self._preview: ReferencePreview | None = None
        self._restart()
        self._steps = 0
        self._missed_commands = 0
        self._inactive_samples = 0
        self._last_innovation = math.nan
        self.get_logger().info(
            f"{what} on {', '.join(str(f) for f in self.declared.files)}")

    def _restart(self) -> None:
        """The filter starts again at the next measurement (at configure and activate)."""
        self._pending: list[FluidPressure] = []
        self._last_stamp_ns: int | None = None   # last sample corrected
        self._predicted = True                    # time update done since that sample
        self._last_duties = (0.0, 0.0)
        self._last_estimate: StateEstimate | None = None   # published for _last_stamp_ns

    def activate(self) -> None:
        self._restart()
        self._publish_diagnostics()

    def deactivate(self) -> None:
        self._pending = []
        self._publish_diagnostics()

    def _on_filter_tuning(self, params) -> None:
        """A covariance changed (``ros2 param set``): the filter keeps its estimate and
        uses the new noise from the next step."""
        self.declared.pilot_kalman = params
        if self.pilot_relay:
            self.estimator.params = params
        self.get_logger().info(f"filter tuning changed: {params}")

    def _on_reference(self, msg: FluidPressure) -> None:
        self._references.add(msg)
        self._drain()

    def _on_preview(self, msg: ReferencePreview) -> None:
        self._previews.add(msg)
        self._drain()

    def _inputs_for(self, sample: FluidPressure):
        """(reference, preview) of a sample: synchronized, those of its stamp (None: not
        in yet); else the newest."""
        if not self._sync:
            return self._references.newest, self._previews.newest
        t = stamps.stamp_ns(sample.header.stamp)
        return self._references.for_sample(t), self._previews.for_sample(t)

    def _on_supply(self, msg: FluidPressure) -> None:
        supply = msg.fluid_pressure - self.loop.atmospheric_pressure_pa
        if self.declared.supply_changed(self.estimator.pilot, supply):
            self.get_logger().info(f"supply {supply / PA_PER_BAR:.3f} bar: pilot stage "
                                   "and charge lag rebuilt")
            # the estimate goes on: only the orifice flows from the supply change (the
            # pilot stage's, the relay inlet's charge lag), as in the MPC's model
            self.estimator.pilot, self.estimator.chamber = (
                self.declared.pilot_relay_models(supply))

    def _on_command(self, msg: ValveCommand) -> None:
        stamp = stamps.stamp_ns(msg.header.stamp)
        if self._last_stamp_ns is None or stamp != self._last_stamp_ns or self._predicted:
            return  # answers an older sample, or already accounted for
        # the duties the solenoids realise (0 inside the PWM dead band), not msg.u
        self._last_duties = (msg.supply_duty, msg.exhaust_duty)
        self._predict()
        self._predicted = True
        self._drain()

    def _predict(self) -> None:
        supply, exhaust = self._last_duties
        if self.pilot_relay:
            self.estimator.predict(supply, exhaust)
        else:
            self.bank.predict(supply - exhaust, self._weights)

    def _on_pressure(self, msg: FluidPressure) -> None:
        if not self.active:
            self._inactive_samples += 1
            return
        stamp = stamps.stamp_ns(msg.header.stamp)
        if stamp == self._last_stamp_ns and self._last_estimate is not None:
            self._pub.publish(self._last_estimate)  # a re-published sample: same estimate
            return
        if self._last_stamp_ns is not None and stamp < self._last_stamp_ns:
            return  # older than what was estimated already
        if any(stamps.stamp_ns(p.header.stamp) == stamp for p in self._pending):
            return  # re-published while it waits: it is in line already
        self._pending.append(msg)
        self._drain()

    def _ready(self, sample: FluidPressure) -> bool:
        if not self._sync:
            return True
        if not self._predicted:
            return False  # the command answering the previous sample is not in yet
        reference, preview = self._inputs_for(sample)
        return reference is not None and (not self.pilot_relay or preview is not None)

    def _drain(self) -> None:
        while self.active and self._pending and self._ready(self._pending[0]):
            self._correct(self._pending.pop(0))

    def _correct(self, sample: FluidPressure) -> None:
        if not self._predicted:  # wall-clock mode: the command did not come in time
            self._missed_commands += 1
            self._predict()
        atm = self.loop.atmospheric_pressure_pa
        y = (sample.fluid_pressure - atm) / PA_PER_BAR
        first = self._last_stamp_ns is None
        reference, preview = self._inputs_for(sample)
        if reference is not None:
            self._reference = reference
        if preview is not None:
            self._preview = preview
        msg = self._estimate_pilot_relay(y, first) if self.pilot_relay else \
            self._estimate_second_order(y, first)
        self._last_stamp_ns = stamps.stamp_ns(sample.header.stamp)
        self._predicted = False
        self._steps += 1
        msg.header.stamp = sample.header.stamp
        msg.header.frame_id = "kalman_estimator"
        self._last_estimate = msg
        self._pub.publish(msg)

    def _estimate_pilot_relay(self, y: float, first: bool) -> StateEstimate:
        if first:
            # start at rest at the first measurement (a filter started elsewhere would see
            # an innovation of whole bars and kick the valve)
            self.estimator.reset(y)
        estimate = self.estimator.correct(y)
        atm = self.loop.atmospheric_pressure_pa
        self._weights = tuple(self.estimator.chamber.weights(estimate.chamber_bar))
        self._last_innovation = estimate.innovation_bar
        return StateEstimate(
            state=list(estimate.state),
            predicted_output_pa=estimate.predicted_chamber_bar * PA_PER_BAR + atm,
            innovation_pa=estimate.innovation_bar * PA_PER_BAR,
            operating_point_pa=estimate.chamber_bar * PA_PER_BAR + atm,
            weights=list(self._weights),
            reference_preview_pa=list(self._preview.pressure_pa)
            if self._preview is not None else [])

    def _estimate_second_order(self, y: float, first: bool) -> StateEstimate:
        atm = self.loop.atmospheric_pressure_pa
        reference = ((self._reference.fluid_pressure - atm) / PA_PER_BAR
                     if self._reference is not None else y)
        if first:
            # start every filter at the first measurement, with the valve closed: a filter
            # started at its operating point would see an innovation of whole bars
            self.bank.reset(y_measured=y, u_applied=0.0)
        estimates, weights, rho, _messages = self.bank.correct(y, reference)
        self._weights = weights
        state, predicted, innovation = self.bank.blend(estimates, weights)
        self._last_innovation = innovation
        return StateEstimate(state=state, predicted_output_pa=predicted * PA_PER_BAR + atm,
                             innovation_pa=innovation * PA_PER_BAR,
                             operating_point_pa=(rho * PA_PER_BAR + atm)
                             if math.isfinite(rho) else math.nan, weights=list(weights))

    def _publish_diagnostics(self) -> None:
        values = {"steps": self._steps, "missed_commands": self._missed_commands,
                  "innovation_bar": f"{self._last_innovation:.5f}",
                  "weights": ", ".join(f"{w:.3f}" for w in self._weights if w),
                  "model": ", ".join(str(f) for f in self.declared.files),
                  "samples_while_inactive": self._inactive_samples,
                  "lifecycle": "active" if self.active else "inactive"}
        level, message = (diagnostics.WARN, "inactive (lifecycle): publishing nothing") \
            if not self.active else (diagnostics.WARN, "no pressure sample yet") \
            if self._steps == 0 else (diagnostics.OK, "estimating")
        self.diagnostics.publish([("estimator", level, message, values)])


def main(args=None) -> int:
    return run(KalmanEstimatorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())

"""The bridge's link supervision (no ROS, no bus), the emulator's core, and both over
python-can's in-process virtual bus."""

import threading
import time

import pytest

from airbrake_ros.can.protocol import valve_protocol
from airbrake_ros.can.valve_emulator import EmulatorSettings, ValveEmulator, load_configuration
from airbrake_ros.core.can import codec as cc
from airbrake_ros.core.can.link import (
    DISCONNECTED,
    FAULT,
    OK,
    WAITING,
    LinkParameters,
    LinkSupervisor,
)
from airbrake_ros.core.parameters import ParameterError, build
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.valve_driver import ValveDriverParameters
from airbrake_ros.system.ros_args import node_parameters, parse_ros_args, ros_args_tokens

BOTH = ("VALVE_PRESSURES", "VALVE_STATE")


def params(**kw):
    return build(LinkParameters, kw)


def ok_link(now=0.0, **kw):
    sup = LinkSupervisor(params(**kw), now_s=now)
    sup.on_connected(now)
    t = now
    for _ in range(2):
        t += 0.01
        for name in BOTH:
            sup.on_status(name, t)
    assert sup.state == OK
    sup.on_controller_command(t)
    sup.pop_transitions()
    return sup, t


# ------------------------------------------------------------------ LinkSupervisor

def test_starts_disconnected_then_waits_then_ok():
    sup = LinkSupervisor(params(), now_s=0.0)
    assert sup.state == DISCONNECTED and sup.connect_due(0.0)
    assert not sup.safe_command_due(0.0)   # nothing to send it on
    sup.on_connected(0.0)
    assert sup.state == WAITING and sup.safe_command_due(0.0)
    sup.on_status("VALVE_PRESSURES", 0.01)
    sup.on_status("VALVE_STATE", 0.0101)
    assert sup.state == WAITING                      # 2 < recovery_frames
    sup.on_status("VALVE_PRESSURES", 0.02)
    assert sup.state == OK and sup.forward_commands(0.02)
    # no controller command yet: the safe state is still what goes out
    assert sup.safe_state_required(0.02)
    sup.on_controller_command(0.021)
    assert not sup.safe_state_required(0.025)
    states = [(t.old_state, t.new_state) for t in sup.pop_transitions()]
    assert states == [(DISCONNECTED, WAITING), (WAITING, OK)]


def test_status_timeout_commands_the_safe_state_at_once():
    sup, t = ok_link()
    last = t
    sup.poll(last + 0.024)
    assert sup.state == OK
    assert sup.next_deadline(last + 0.02) == pytest.approx(last + 0.025)
    sup.poll(last + 0.0251)
    assert (sup.state, sup.fault) == (FAULT, "status_timeout")
    assert not sup.forward_commands(last + 0.0251)
    assert sup.safe_command_due(last + 0.0251)       # at once ...
    sup.on_safe_sent(last + 0.0251)
    assert not sup.safe_command_due(last + 0.03)
    assert sup.safe_command_due(last + 0.0352)       # ... then every period
    assert sup.faults["status_timeout"] == 1
    # recovery: three valid frames with both messages fresh
    for i, name in enumerate(["VALVE_PRESSURES", "VALVE_STATE", "VALVE_PRESSURES"]):
        sup.on_status(name, last + 0.1 + i * 0.001)
    assert sup.state == OK
    tr = sup.pop_transitions()
    assert [x.new_state for x in tr] == [FAULT, OK] and "recovered" in tr[-1].detail


def test_a_run_of_bad_frames_is_a_fault_with_its_reason():
    sup, t = ok_link(bad_frame_limit=2)
    sup.on_rejected("crc", t + 0.01)
    assert sup.state == OK                           # one bad frame is tolerated
    sup.on_status("VALVE_STATE", t + 0.0101)
    sup.on_rejected("crc", t + 0.02)
    assert sup.state == OK                           # the run was broken by a good frame
    sup.on_rejected("dlc", t + 0.0201)
    assert (sup.state, sup.fault) == (FAULT, "bad_frames") and "dlc" in sup.detail
    assert sup.safe_command_due(t + 0.0201)
    n = len(sup.pop_transitions())
    for k in range(10):                              # no transition storm
        sup.on_rejected("dlc", t + 0.03 + k * 0.01)
    assert len(sup.pop_transitions()) == 0 and n == 1
    # the sender falls silent while in fault: the reason becomes the time-out
    sup.poll(t + 0.2)
    assert sup.fault == "status_timeout"


def test_module_fault_and_the_controller_watchdog():
    sup, t = ok_link()
    sup.on_status("VALVE_STATE", t + 0.01, module_fault="chamber_sensor fault")
    assert (sup.state, sup.fault) == (FAULT, "module_fault")
    for k in range(3):
        sup.on_status("VALVE_PRESSURES", t + 0.02 + k * 0.01)
        sup.on_status("VALVE_STATE", t + 0.0201 + k * 0.01)
    assert sup.state == OK
    now = t + 0.05
    sup.on_controller_command(now)
    assert not sup.safe_state_required(now + 0.1)
    assert sup.safe_state_required(now + 0.1001)     # command_timeout_s = 0.1
    assert sup.forward_commands(now + 0.2)           # a new command is still forwarded


def test_reconnect_back_off_doubles_up_to_the_limit_and_resets():
    sup = LinkSupervisor(params(reconnect_initial_s=0.1, reconnect_max_s=0.5), now_s=0.0)
    waits, now = [], 0.0
    for _ in range(5):
        assert sup.connect_due(now)
        sup.on_connect_failed(now, "refused")
        waits.append(round(sup.next_connect_s - now, 6))
        assert not sup.connect_due(now + waits[-1] - 1e-6)
        now = sup.next_connect_s
    assert waits == [0.1, 0.2, 0.4, 0.5, 0.5]
    assert sup.next_deadline(now - 0.05) == sup.next_connect_s
    sup.on_connected(now)
    sup.on_disconnected(now + 1, "BrokenPipeError")
    assert sup.state == DISCONNECTED and sup.next_connect_s == pytest.approx(now + 1.1)
    assert sup.connections == 1 and sup.connect_failures == 5


def test_send_failures_close_the_connection_after_the_limit():
    sup, t = ok_link(tx_failure_limit=3)
    assert not sup.on_send_failed(t, "full")
    assert not sup.on_send_failed(t, "full")
    sup.on_send_ok()
    assert not sup.on_send_failed(t, "full")
    assert not sup.on_send_failed(t, "full")
    assert sup.on_send_failed(t, "full")


def test_parameters_are_checked():
    with pytest.raises(ParameterError, match="reconnect_max_s"):
        params(reconnect_initial_s=1.0, reconnect_max_s=0.5)
    with pytest.raises(ParameterError, match="status_timeout_s"):
        params(status_timeout_s=0.0)


# ------------------------------------------------------------------ the emulator core

@pytest.fixture(scope="module")
def plant_params():
    from airbrake_ros.core.parameters import load
    from airbrake_ros.system.config import config_dir
    return load(PlantParameters, [config_dir() / "plant.yaml"], "plant_sim")


def make_emulator(plant_params, **settings):
    return ValveEmulator(plant_params, build(ValveDriverParameters, {}),
                         build(EmulatorSettings, settings), now_s=0.0)


def test_emulator_drives_the_plant_from_command_frames_only(plant_params):
    emu = make_emulator(plant_params)
    proto = emu.protocol
    bridge = cc.FrameDecoder(proto, cc.BRIDGE_RX)
    counter = cc.AliveCounter()
    frames = []
    t = 0.0
    for k in range(30):                      # 0.3 s of full supply, a command per 10 ms
        t = 0.01 * (k + 1)
        frames += emu.due_frames(t)
        emu.handle_frame(*proto.encode_command(1.0, 0.0, cc.MODE_NORMAL, k + 1,
                                               counter.next()), t + 0.002)
    assert emu.plant.chamber_pressure_gauge_pa > 3.5e5
    assert emu.driver.accepted_count == 30
    decoded = [bridge.decode(i, d) for i, d in frames]
    assert all(r.accepted for r in decoded)
    last = [r.value for r in decoded if r.name == "VALVE_STATE"][-1]
    assert (last.mode, last.supply_duty, last.command_timeout) == (0, 1.0, False)
    assert [r.value for r in decoded if r.name == "VALVE_PRESSURES"][-1].command_sequence == 29
    # a bad frame (wrong CRC) moves nothing and is counted in the state frame
    i, d = proto.encode_command(0.0, 1.0, cc.MODE_NORMAL, 31, counter.next())
    emu.handle_frame(i, bytes([d[0] ^ 0xFF]) + d[1:], t + 0.005)
    assert emu.driver.output(emu.time_s, emu.plant.chamber_pressure_gauge_pa)[:2] == (1.0, 0.0)
    st = [bridge.decode(*f).value for f in emu.due_frames(t + 0.01)][1]
    assert st.fault_command_rejected and st.rejected_commands == 1
    # the module's watchdog: no valid command for 0.1 s -> hold
    frames = emu.due_frames(t + 0.2)
    st = bridge.decode(*frames[1]).value
    assert (st.mode, st.command_timeout) == (cc.MODE_HOLD, True)


def test_the_watchdogs_hold_is_on_the_bus_when_it_is_applied(plant_params):
    """No command for command_timeout_s: the module holds, and its VALVE_STATE says so at
    once (an extra frame between two periods), not at the next status period."""
    def module(**settings):     # the module's watchdog of config/valve_emulator.yaml
        return ValveEmulator(plant_params, build(ValveDriverParameters,
                                                 {"command_timeout_s": 0.03}),
                             build(EmulatorSettings, settings), now_s=0.0)
    emu = module()
    proto, bridge, counter = emu.protocol, cc.FrameDecoder(emu.protocol, cc.BRIDGE_RX), \
        cc.AliveCounter()
    timeout = 0.03
    for k in range(10):
        emu.due_frames(0.01 * (k + 1))
        emu.handle_frame(*proto.encode_command(0.2, 0.0, cc.MODE_NORMAL, k + 1,
                                               counter.next()), 0.01 * (k + 1) + 0.002)
    last_command = 0.102
    for t in (0.11, 0.12, 0.13):        # the status periods before the deadline (0.132)
        assert len(emu.due_frames(t)) == 2
    # the loop wakes for the watchdog, between two status periods (0.13 and 0.14)
    wake = emu.next_deadline()
    assert last_command + timeout < wake < 0.14
    assert wake == pytest.approx(last_command + timeout + 2 * emu.plant.dt_s, abs=1e-5)
    assert emu.due_frames(wake - 0.002) == []           # before: still normal, nothing
    frames = emu.due_frames(wake)
    decoded = [bridge.decode(*f) for f in frames]
    assert [r.name for r in decoded] == ["VALVE_STATE"]
    st = decoded[0].value
    assert (st.mode, st.command_timeout) == (cc.MODE_HOLD, True)
    assert emu.due_frames(wake + 0.001) == []            # sent once
    assert emu.next_deadline() == pytest.approx(0.14)   # the grid goes on
    assert len(emu.due_frames(0.14)) == 2
    # without state_on_change the hold shows at the next period only
    quiet = module(state_on_change=False)
    quiet.due_frames(0.01)
    quiet.handle_frame(*proto.encode_command(0.2, 0.0, cc.MODE_NORMAL, 1, 0), 0.012)
    for t in (0.02, 0.03, 0.04):
        quiet.due_frames(t)
    assert quiet.next_deadline() == pytest.approx(0.05)
    assert quiet.due_frames(0.0435) == []                # held since 0.042, not reported
    st = cc.FrameDecoder(proto, cc.BRIDGE_RX).decode(*quiet.due_frames(0.05)[1]).value
    assert st.mode == cc.MODE_HOLD and quiet.stats["state_on_change"] == 0


def test_status_frames_keep_their_period(plant_params):
    emu = make_emulator(plant_params)
    times = []
    t = 0.0
    while t < 0.2:
        t += 0.0007
        if emu.due_frames(t):
            times.append(t)
    assert len(times) == 20
    assert all(0.009 <= b - a <= 0.0111 for a, b in zip(times, times[1:]))


@pytest.mark.parametrize("fault,reason", [
    ("corrupt_crc", "crc"), ("wrong_dlc", "dlc"), ("unknown_id", "unknown_id"),
    ("out_of_range", "out_of_range"), ("freeze_counter", "counter_repeated"),
    ("counter_jump", "counter_jump")])
def test_each_injected_fault_is_rejected_for_its_reason(plant_params, fault, reason):
    emu = make_emulator(plant_params)
    bridge = cc.FrameDecoder(emu.protocol, cc.BRIDGE_RX)
    for k in range(3):
        assert all(bridge.decode(*f).accepted for f in emu.due_frames(0.01 * (k + 1) + 5e-4))
    emu.set_fault(fault, 100.0, 0.0, 0.035)
    results = [bridge.decode(*f) for k in range(4) for f in emu.due_frames(0.0405 + 0.01 * k)]
    assert len(results) == 8
    if fault == "freeze_counter":
        assert all(r.accepted for r in results[:2])  # the value it freezes at is new once
        results = results[2:]
    assert all(r.rejected for r in results), results
    assert {r.reason for r in results} == {reason}
    emu.set_fault("none", 100.0, 0.0, 0.08)
    results = [bridge.decode(*f) for k in range(3) for f in emu.due_frames(0.0905 + 0.01 * k)]
    assert all(r.accepted for r in results[2:])      # one resync frame at most per message


def test_silence_drop_sensor_fault_and_timed_faults(plant_params):
    emu = make_emulator(plant_params, fault="silent")
    assert emu.due_frames(0.01) == []
    emu.set_fault("drop", 50.0, 0.0, 0.01)
    sent = sum(len(emu.due_frames(0.01 * k)) for k in range(2, 202))
    assert 120 < sent < 280                          # about half of 400
    emu.set_fault("sensor_fault", 100.0, 0.05, 2.02)  # for 50 ms
    bridge = cc.FrameDecoder(emu.protocol, cc.BRIDGE_RX)
    st = bridge.decode(*emu.due_frames(2.03)[1]).value
    assert st.sensor_fault and st.faults == ("chamber_sensor",)
    emu.due_frames(2.08)
    assert emu.fault == "none"                       # the duration ran out


# --------------------------------------------------------------- command line parsing

def test_emulator_command_line_like_a_node(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("valve_emulator:\n  ros__parameters:\n    status_period_s: 0.02\n"
                 "plant_sim:\n  ros__parameters:\n    supply_pressure_gauge_pa: 7.0e5\n"
                 "    clock_mode: lockstep\n")
    files, over = parse_ros_args(["--ros-args", "--params-file", str(f), "-p",
                                  "port:=1234", "-p", "use_sim_time:=false", "-r",
                                  "a:=b", "--"])
    assert files == [str(f)] and over == {"port": 1234, "use_sim_time": False}
    s, bus, drv, plant, envelope = load_configuration(
        ["--ros-args", "--params-file", str(f), "-p", "port:=1234", "-p",
         "use_sim_time:=false", "-p", "over_pressure_latch:=false"])
    assert (s.status_period_s, bus.port, drv.safe_state) == (0.02, 1234, "hold")
    assert not envelope.over_pressure_latch
    assert plant.supply_pressure_gauge_pa == 7.0e5      # the plant_sim section
    with pytest.raises(ParameterError, match="status_perod_s.*did you mean"):
        load_configuration(["--ros-args", "-p", "status_perod_s:=0.1"])
    with pytest.raises(ParameterError, match="fault"):
        load_configuration(["--ros-args", "-p", "fault:=meltdown"])
    with pytest.raises(ParameterError):
        parse_ros_args(["--ros-args", "--bogus"])


def test_node_parameters_of_a_full_command_line(tmp_path):
    """What can_bridge reads before rclpy.init: the --ros-args blocks of its argv, the
    files' node and wildcard sections, overrides winning, rclpy's own parameters left out."""
    f = tmp_path / "p.yaml"
    f.write_text("/**:\n  ros__parameters:\n    port: 1\n    use_sim_time: false\n"
                 "can_bridge:\n  ros__parameters:\n    dds_transport: rmw_default\n"
                 "valve_emulator:\n  ros__parameters:\n    port: 2\n")
    argv = ["can_bridge", "--ros-args", "--params-file", str(f), "--", "extra",
            "--ros-args", "-p", "port:=3"]
    assert ros_args_tokens(argv) == ["--params-file", str(f), "-p", "port:=3"]
    files, values = node_parameters(ros_args_tokens(argv), "can_bridge")
    assert files == [str(f)] and values == {"port": 3, "dds_transport": "rmw_default"}
    with pytest.raises(ParameterError, match="no such file"):
        node_parameters(["--params-file", str(tmp_path / "missing.yaml")], "can_bridge")


# -------------------------------------------------- bridge engine + emulator, virtual bus

def test_engine_and_emulator_over_the_virtual_bus(plant_params):
    """In one process: the bridge's I/O engine and the emulator's loop on python-can's
    virtual bus; silence of the emulator -> safe state; its return -> forwarding."""
    from airbrake_ros.can.bridge_engine import CanBridgeEngine, EngineCallbacks
    from airbrake_ros.can.bus import CanBusSettings
    from airbrake_ros.can.valve_emulator import run
    from airbrake_ros.core.valve_driver import ValveCommand
    channel = f"airbrake-test-{time.monotonic_ns()}"
    bus_settings = CanBusSettings(interface="virtual", channel=channel)
    pressures, transitions = [], []
    engine = CanBridgeEngine(bus_settings, params(), valve_protocol(),
                             callbacks=EngineCallbacks(
                                 on_pressures=lambda v, t, f: pressures.append(v),
                                 on_transition=transitions.append)).start()

    def start_emulator():
        stop = threading.Event()
        th = threading.Thread(target=run, args=(build(EmulatorSettings, {}), bus_settings,
                                                build(ValveDriverParameters, {}),
                                                plant_params, stop),
                              kwargs=dict(log=lambda m: None), daemon=True)
        th.start()
        return stop, th

    def wait(cond, timeout=3.0):
        end = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < end
            time.sleep(0.005)

    try:
        stop, th = start_emulator()
        wait(lambda: engine.link.state == OK)
        seq = 0

        def command(supply):
            nonlocal seq
            seq += 1
            return engine.submit_command(ValveCommand(u=supply, supply_duty=supply,
                                                      exhaust_duty=0.0, sequence=seq))
        for _ in range(30):
            assert command(1.0) is None
            time.sleep(0.01)
        assert pressures[-1].chamber_pressure_pa > 1.5e5 + 101325.0
        assert pressures[-1].command_sequence == seq & 0xFF
        assert command(float("nan")) == "rejected: not_finite"
        stop.set()
        th.join()
        wait(lambda: engine.link.state == FAULT)
        assert engine.link.fault == "status_timeout"
        assert command(1.0).startswith("held")
        time.sleep(0.05)
        assert engine.tx_stats["sent_safe"] >= 3
        stop, th = start_emulator()
        wait(lambda: engine.link.state == OK)
        assert command(0.5) is None
        snap = engine.snapshot()
        assert snap["state"] == OK and snap["command_rejected_not_finite"] == 1
        stop.set()
        th.join()
    finally:
        engine.stop()
    kinds = [(t.old_state, t.new_state) for t in transitions]
    assert (OK, FAULT) in kinds and kinds[-1][1] in (OK, FAULT)


# ------------------------------------------------------- the latency model of the swap

def test_latency_model_without_latency_is_the_lockstep_loop(plant_params):
    """core.closed_loop.simulate with no command delay = without the option, sample for
    sample (which the integration tests show equal to plant_sim in lockstep)."""
    import numpy as np

    from airbrake_ros.core.closed_loop import simulate
    from airbrake_ros.core.control.pid import PidController, PidParameters

    profile = lambda t: 4.0e5 if 0.1 <= t < 0.6 else 0.0  # noqa: E731
    pids = [PidController(build(PidParameters, {})) for _ in range(3)]
    a = simulate(plant_params, lambda t, r, y: pids[0].make_step(y / 1e5, r / 1e5),
                 profile, 0.8)
    b = simulate(plant_params, lambda t, r, y: pids[1].make_step(y / 1e5, r / 1e5),
                 profile, 0.8, command_delay_steps=lambda k: 0)
    np.testing.assert_array_equal(a.pressure_pa, b.pressure_pa)
    np.testing.assert_array_equal(a.u, b.u)
    # 3 ms late: the same first sample after the step, then the response lags
    c = simulate(plant_params, lambda t, r, y: pids[2].make_step(y / 1e5, r / 1e5),
                 profile, 0.8, command_delay_steps=lambda k: 3)
    k = int(round(0.1 / 0.01))
    assert c.pressure_pa[k] == a.pressure_pa[k]
    assert c.pressure_pa[k + 1] < a.pressure_pa[k + 1]


#: What the CAN latency model gave (``simulate_with_latency`` of analysis/latency.py,
#: before core.closed_loop.simulate took its options) for the loop of
#: :func:`test_latency_model_is_the_one_it_replaced`: pressures (gauge Pa, on the 50 Pa
#: grid) and commands, sample by sample.
LATENCY_MODEL_PRESSURE_PA = [
    -25.0, -25.0, -25.0, -25.0, -25.0, -25.0, -25.0, -25.0, 10925.0, 17425.0, 22425.0,
    27225.0, 31775.0, 36125.0, 40225.0, 44175.0, 47975.0, 64525.0, 87425.0, 110325.0,
    133125.0, 155925.0, 178725.0, 201475.0, 224175.0, 246875.0, 269575.0, 292175.0,
    312825.0, 321475.0, 313225.0, 280625.0, 246825.0, 216425.0, 189025.0, 164325.0,
    143975.0, 138725.0, 141075.0, 153625.0, 175925.0]
LATENCY_MODEL_U = [
    0.000625, 0.000625, 0.000625, 0.000625, 0.000625, 0.000625] + [1.0] * 16 + [
    0.531875, -0.03687499999999955, -0.6043750000000003] + [-1.0] * 8 + [
    -0.410625, 0.27437500000000004, 0.8918749999999998, 1.0, 1.0, 1.0, 1.0, 0.601875]


def test_latency_model_is_the_one_it_replaced(plant_params):
    """Command delays that change every period (0-25 ms), 50 Pa quantization and a 4 ms
    old reference give exactly what the separate latency model gave."""
    import numpy as np

    from airbrake_ros.core.closed_loop import simulate
    from airbrake_ros.core.control.pid import PidController, PidParameters

    pid = PidController(build(PidParameters, {}))
    rec = simulate(plant_params, lambda t, r, y: pid.make_step(y / 1e5, r / 1e5),
                   lambda t: 2.0e5 if t >= 0.05 else 0.0, 0.4,
                   command_delay_steps=lambda k: (3, 0, 12, 25)[k % 4],
                   pressure_resolution_pa=50.0, reference_lag_s=0.004)
    np.testing.assert_array_equal(rec.pressure_pa, LATENCY_MODEL_PRESSURE_PA)
    np.testing.assert_array_equal(rec.u, LATENCY_MODEL_U)


def test_latency_model_keeps_commands_in_order(plant_params):
    """A command later than a period still applies after its predecessor (FIFO), and a
    delay beyond the driver's time-out gives its safe state, as on the bench."""
    from airbrake_ros.core.closed_loop import simulate
    opened = []

    def controller(t, r, y):
        opened.append(t)
        return 1.0 if t < 0.05 else -1.0

    rec = simulate(plant_params, controller, lambda t: 0.0, 0.3,
                   command_delay_steps=lambda k: 25 if k == 0 else 0)   # the first: 25 ms late
    # commands 1 and 2 (exhaust) queue behind command 0 (supply): nothing moves before
    # 25 ms, then command 0 applies and is overtaken at once by the queued ones
    assert rec.pressure_pa[1] == rec.pressure_pa[0] and rec.pressure_pa[2] == rec.pressure_pa[0]
    rec = simulate(plant_params, lambda t, r, y: 1.0, lambda t: 0.0, 0.5,
                   command_delay_steps=lambda k: 150 if k == 0 else 0)
    assert rec.pressure_pa[10] == rec.pressure_pa[0]   # held: no command applied yet
    assert rec.pressure_pa[-1] > 2.0e5                 # ... until the queue drains


def test_emulator_measures_latency_of_late_commands(plant_params):
    """Commands name the sample they answer with its 4-bit counter; after a stall longer
    than 16 periods the backlog still gets the right latencies (commands come in order)."""
    emu = make_emulator(plant_params)
    proto = emu.protocol
    bridge = cc.FrameDecoder(proto, cc.BRIDGE_RX)
    samples = []                               # (time, VP counter)
    counter = cc.AliveCounter()
    for k in range(40):
        t = 0.01 * (k + 1) + 1e-4
        for i, d in emu.due_frames(t):
            r = bridge.decode(i, d)
            if r.name == "VALVE_PRESSURES":
                samples.append((t, r.value.counter))
        if k == 0:                             # the first sample is answered in time
            emu.handle_frame(*proto.encode_command(0.0, 0.0, 0, 1, counter.next(),
                                                   sample_counter=samples[0][1]), t + 0.002)
    for t, c in samples[1:30]:                 # then a stall: answered all at once, 0.45 s
        emu.handle_frame(*proto.encode_command(0.0, 0.0, 0, 1, counter.next(),
                                               sample_counter=c), 0.45)
    # a safe-state frame of the bridge answers no sample: no latency
    emu.handle_frame(*proto.encode_command(0.0, 0.0, 1, 1, counter.next()), 0.451)
    got = list(emu.command_delays_ms)
    want = [2.0] + [(0.45 - t) * 1e3 for t, _c in samples[1:30]]
    assert got == pytest.approx(want, abs=1e-6)
    assert max(got) > 400.0                    # 43 periods late, beyond the counter's wrap


def test_emulator_latency_attribution_resynchronises(plant_params):
    """The first command (and one after skipped samples) names the newest such sample."""
    emu = make_emulator(plant_params)
    proto = emu.protocol
    bridge = cc.FrameDecoder(proto, cc.BRIDGE_RX)
    samples = []
    for k in range(100):                       # 1 s of samples nobody answered
        t = 0.01 * (k + 1) + 1e-4
        samples += [(t, bridge.decode(i, d).value.counter) for i, d in emu.due_frames(t)
                    if i == proto.ids["VALVE_PRESSURES"]]
    counter = cc.AliveCounter()
    t_last, c_last = samples[-1]
    emu.handle_frame(*proto.encode_command(0.0, 0.0, 0, 1, counter.next(),
                                           sample_counter=c_last), t_last + 0.002)
    # the next command names an older sample (not the expected next one): the newest
    # sample with that counter
    t_next = t_last + 0.05
    emu.handle_frame(*proto.encode_command(0.0, 0.0, 0, 2, counter.next(),
                                           sample_counter=samples[-6][1]), t_next)
    assert list(emu.command_delays_ms)[0] == pytest.approx(2.0, abs=1e-6)
    assert list(emu.command_delays_ms)[1] == pytest.approx((t_next - samples[-6][0]) * 1e3)

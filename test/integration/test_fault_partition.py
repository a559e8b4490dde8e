"""The network partition row of the fault campaign (``airbrake faults --faults
network_partition``; issue 12, section 4; doc/safety.md section 9).

A "controller host" (pid_controller, reference_generator) and a "valve host" (plant_sim,
mcap_recorder, the probe) in two network namespaces joined by a veth pair, DDS on that
link only; the link goes down for 2 s. Goals: both sides detect it (the valve side holds
within three control periods: 30 ms, up to 100 ms allowed on the shared 2-core machine,
where the 30 ms liveliness lease alone takes most of it), the chamber stays within
0.2 bar of what it held, never above the envelope, and the loop comes back by itself once
the link is up. Namespaces and link are gone afterwards, also when the row fails. Where
namespaces are not permitted the test skips with the error that says so; a bench the
overloaded machine does not let hold 3 bar before the fault skips with the measurement.
"""

import subprocess
import time

import pytest

from airbrake_ros.runner import faults, partition


def _namespaces() -> set[str]:
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return {line.split()[0] for line in out.splitlines() if line.strip()}


@pytest.fixture(scope="module")
def row(tmp_path_factory):
    why = partition.permitted()
    if why is not None:
        pytest.skip(why)
    out = tmp_path_factory.mktemp("partition")
    # the hosts' DDS is on the veth link only: no other test's domain reaches it
    domain = 140 + int(time.monotonic_ns() // 1000) % 2
    rows = faults.run_campaign(out, ["network_partition"], ("hold",), domain, log=print)
    assert not {partition.CTL_NS, partition.VALVE_NS} & _namespaces()
    r = rows[0]
    if r.get("note", "").startswith("not run"):
        pytest.skip(f"network_partition: {r['note']}")
    return r


def test_the_two_hosts_are_made_and_deleted_without_leftovers():
    why = partition.permitted()
    if why is not None:
        pytest.skip(why)
    try:
        partition.create()
        assert {partition.CTL_NS, partition.VALVE_NS} <= _namespaces()
        ping = subprocess.run(["ip", "-n", partition.CTL_NS, "-br", "addr", "show",
                               partition.CTL_IF], capture_output=True, text=True).stdout
        assert f"{partition.CTL_ADDR}/{partition.PREFIX_LEN}" in ping
        partition.create()     # a leftover is cleaned up first, not an error
    finally:
        partition.cleanup()
    assert not {partition.CTL_NS, partition.VALVE_NS} & _namespaces()
    links = subprocess.run(["ip", "-br", "link"], capture_output=True, text=True).stdout
    assert partition.CTL_IF not in links and partition.VALVE_IF not in links


def test_both_hosts_detect_the_partition_and_the_valve_holds(row):
    assert row["link_down_s"] >= 1.9
    assert row["detected_by"] == "plant_sim"
    assert row["detection_ms"] is not None and row["detection_ms"] < 100.0
    assert row["also_detected"].startswith("pid_controller") \
        and "not detected" not in row["also_detected"]
    assert row["safe_state_ms"] is not None and row["safe_state_ms"] < 100.0
    assert row["max_off_held_bar"] < 0.2
    assert row["max_pressure_bar"] < row["envelope_bar"]


def test_the_loop_comes_back_by_itself_when_the_link_is_up(row):
    # the writers repair the 2 s the link lost (reliable, 1000 deep) before anything new
    # arrives; the valve side rejects those stale commands
    assert row["recovered_s"] is not None and row["recovered_s"] < 8.0
    assert row["recording"] == "complete"

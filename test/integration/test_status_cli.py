"""``airbrake status`` over DDS: the bench's nodes, grouped by role, with the valve side's
owner and arming, and a node that sends no diagnostics shown STALE."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent
CONFIG = Path(__file__).resolve().parents[2] / "config"


@pytest.fixture
def domain(monkeypatch):
    """This file's ROS domain: 135 or 136."""
    domain = 135 + int(time.monotonic_ns() // 1000) % 2
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return domain


def test_status_shows_the_bench_like_a_diagnostic_aggregator(domain):
    procs = [subprocess.Popen([str(BIN / exe), "--ros-args", *args],
                              stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                              process_group=0)
             for exe, args in (("plant_sim", ["-p", "clock_mode:=realtime", "-p",
                                              "command_owner:=pid", "-p",
                                              "diagnostics_period_s:=0.2"]),
                               ("reference_generator", ["--params-file", str(
                                   CONFIG / "scenarios" / "step_4bar.yaml")]))]
    try:
        deadline = time.monotonic() + 60   # discovery from a new process, a loaded machine
        while True:
            result = subprocess.run([str(BIN / "airbrake"), "status", "--json",
                                     "--wait-s", "1.5", "--domain-id", str(domain)],
                                    capture_output=True, text=True, timeout=60)
            status = json.loads(result.stdout)
            if {"plant_sim", "reference_generator"} <= set(status["nodes"]) \
                    and "valve side" in status["groups"]:
                break
            assert time.monotonic() < deadline, result.stdout + result.stderr
        assert result.returncode == 1                     # a STALE node
        valve = status["groups"]["valve side"][0]
        assert valve["node"] == "plant_sim" and valve["level"] == "WARN"
        assert valve["values"]["armed"] == "False" and "disarmed" in valve["message"]
        assert status["owner"]["owner"] == "pid" and not status["owner"]["armed"]
        stale = status["groups"]["reference"][0]
        assert stale["node"] == "reference_generator" and stale["level"] == "STALE"
        while True:       # the text form (discovery from a new process may take a while)
            text = subprocess.run([str(BIN / "airbrake"), "status", "--wait-s", "1.5",
                                   "--domain-id", str(domain)], capture_output=True,
                                  text=True, timeout=60).stdout
            if "reference_generator:" in text and "valve owner: pid" in text:
                break
            assert time.monotonic() < deadline, text
        assert "valve owner: pid (disarmed" in text and "STALE reference_generator" in text
    finally:
        for proc in procs:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(10)

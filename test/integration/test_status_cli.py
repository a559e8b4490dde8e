"""``airbrake status`` over DDS: the bench's nodes, grouped by role, with the valve side's
owner and arming, and a node that sends no diagnostics shown STALE."""

import json
import os
import subprocess
import time
from pathlib import Path

from dds_harness import BIN, start_node, stop_processes

CONFIG = Path(__file__).resolve().parents[2] / "config"


def test_status_shows_the_bench_like_a_diagnostic_aggregator(domain):
    procs = [start_node(exe, *args, log=Path(os.devnull))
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
        stop_processes(procs)

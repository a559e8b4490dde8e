"""Two benches share one DDS domain, each in its own namespace (``airbrake bench
--namespace``, which gives every node ``-r __ns:=``): both run their experiment to the end,
each bag holds only its own bench's topics, under their resolved names, and each bench's
metrics come from its own loop."""
import json
import os
import subprocess
import sys
from pathlib import Path

from airbrake_ros.bag.reader import bag_summary
from airbrake_ros.interface import topics

DOMAIN_ID = 147
AIRBRAKE = str(Path(sys.executable).parent / "airbrake")


def test_two_namespaced_benches_in_one_domain(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    benches = {"/bench_a": "pid", "/bench_b": "pid"}
    procs = {ns: subprocess.Popen(
        [AIRBRAKE, "bench", "--scenario", "step_4bar", "--controller", controller,
         "--namespace", ns, "--domain-id", str(DOMAIN_ID),
         "--out", str(tmp_path / ns[1:])],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for ns, controller in benches.items()}
    outputs = {ns: p.communicate(timeout=300)[0] for ns, p in procs.items()}
    for ns, p in procs.items():
        assert p.returncode == 0, f"{ns}:\n{outputs[ns]}"
    for ns in benches:
        other = next(n for n in benches if n != ns)
        counts = bag_summary(tmp_path / ns[1:] / "bag")["counts"]
        for topic in (topics.CHAMBER_PRESSURE, topics.REFERENCE_PRESSURE,
                      topics.VALVE_COMMAND, "clock"):   # /clock moved into the namespace
            assert counts.get(topics.resolve(topic, ns), 0) > 100, (ns, topic, counts)
        assert not [t for t in counts if not t.startswith(ns + "/")], (ns, counts)
        assert not [t for t in counts if t.startswith(other)], (ns, counts)
        metrics = json.loads((tmp_path / ns[1:] / "metrics.json").read_text())
        assert metrics["namespace"] == ns
        charge = metrics["steps"][0]
        assert charge["target_bar"] == 4.0 and charge["rise_time_s"] < 0.6, charge

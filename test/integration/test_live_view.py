"""The live view: a WebSocket client of the Foxglove protocol (what the Foxglove app does)
subscribes to the chamber pressure served by ``airbrake live`` while plant_sim runs and
decodes the samples: CDR of sensor_msgs/FluidPressure with its ros2msg schema, on the
channel of the resolved ROS name -- what the bags hold, so that the shipped layout opens
both. The layout shipped in config/ is the one the code makes."""
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import FluidPressure
from websockets.sync.client import connect

from airbrake_ros.interface import topics
from airbrake_ros.system import config as config_files
from airbrake_ros.system.live_layout import SHIPPED, layout_json

DOMAIN_ID = "148"
ATMOSPHERE_PA = 101325.0
MESSAGE_DATA = 0x01   # server binary opcode of the Foxglove WebSocket protocol


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_shipped_layout_is_the_benchs():
    assert config_files.path(str(SHIPPED)).read_text() == layout_json("/")
    layout = json.loads(layout_json("/bench2"))
    assert "/bench2/brake/chamber_pressure.fluid_pressure" in json.dumps(layout)


def test_a_foxglove_client_decodes_the_chamber_pressure_while_the_bench_runs(tmp_path):
    port = free_port()
    env = dict(os.environ, ROS_DOMAIN_ID=DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    bin_dir = Path(sys.executable).parent
    plant = subprocess.Popen(
        [str(bin_dir / "plant_sim"), "--ros-args", "--params-file",
         str(config_files.path("plant.yaml")), "-p", "initial_chamber_pressure_gauge_pa:=2.0e5"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
        start_new_session=True)
    live = subprocess.Popen([str(bin_dir / "airbrake"), "live", "--port", str(port)], env=env,
                            stdout=open(tmp_path / "live.log", "wb"),
                            stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                             open_timeout=5)
                break
            except OSError:
                assert time.monotonic() < deadline and live.poll() is None, \
                    (tmp_path / "live.log").read_text()
                time.sleep(0.2)
        with ws:
            wanted = topics.resolve(topics.CHAMBER_PRESSURE)
            channel, samples = None, []
            while len(samples) < 20:
                assert time.monotonic() < deadline, (channel, samples)
                frame = ws.recv(timeout=30)
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    for c in msg.get("channels", []) if msg["op"] == "advertise" else []:
                        if c["topic"] == wanted:
                            channel = c
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                {"id": 7, "channelId": c["id"]}]}))
                    continue
                op, subscription, _log_ns = struct.unpack_from("<BIQ", frame)
                if op == MESSAGE_DATA and subscription == 7:
                    samples.append(deserialize_message(frame[13:], FluidPressure))
        assert channel["encoding"] == "cdr" and channel["schemaEncoding"] == "ros2msg"
        assert channel["schemaName"] == "sensor_msgs/msg/FluidPressure"
        assert "float64 fluid_pressure" in channel["schema"]
        gauge_bar = [(s.fluid_pressure - ATMOSPHERE_PA) / 1e5 for s in samples]
        assert all(abs(p - 2.0) < 0.2 for p in gauge_bar), gauge_bar   # disarmed: held
        assert len({(s.header.stamp.sec, s.header.stamp.nanosec) for s in samples}) > 10
    finally:
        for proc in (live, plant):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        for proc in (live, plant):
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    assert live.returncode in (0, -signal.SIGINT, 130), (tmp_path / "live.log").read_text()

"""``airbrake bag info|recover|play`` (through ``airbrake_ros.cli.bag``): output, and a
clear message with a non-zero exit for every kind of bad bag."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml
from rclpy.serialization import serialize_message
from sensor_msgs.msg import FluidPressure

from airbrake_ros.bag.writer import BagWriter
from airbrake_ros.cli import bag as bag_cli
from airbrake_ros.interface import topics

T0 = 1_700_000_000_000_000_000


def make_bag(path, n=200, custom=None):
    with BagWriter(path, chunk_size_bytes=2048, custom_data=custom) as w:
        w.add_topic(topics.CHAMBER_PRESSURE, "sensor_msgs/msg/FluidPressure")
        w.add_topic("/slow", "sensor_msgs/msg/FluidPressure")
        for i in range(n):
            w.write(topics.CHAMBER_PRESSURE,
                    serialize_message(FluidPressure(fluid_pressure=float(i))),
                    T0 + i * 10_000_000)
            if i % 10 == 0:
                w.write("/slow", serialize_message(FluidPressure()), T0 + i * 10_000_000)
    return path


def run(capsys, *argv):
    code = bag_cli.main(list(argv))
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return code, out, err


def test_info_shows_topics_types_counts_duration_and_rates(tmp_path, capsys):
    bag = make_bag(tmp_path / "b", custom={"scenario": "step_4bar"})
    code, out, err = run(capsys, "bag", "info", str(bag))
    assert code == 0, err
    assert "duration:     1.990 s" in out and "messages:     220" in out
    assert "custom_data:  scenario=step_4bar" in out
    line = next(ln for ln in out.splitlines() if ln.startswith(topics.CHAMBER_PRESSURE))
    assert "sensor_msgs/msg/FluidPressure" in line and " 200 " in line and "100.00" in line
    slow = next(ln for ln in out.splitlines() if ln.startswith("/slow"))
    assert " 20 " in slow and "10.00" in slow
    code, out, _ = run(capsys, "bag", "info", "--json", str(bag))
    info = json.loads(out)
    assert code == 0 and info["topics"]["/slow"]["rate_hz"] == pytest.approx(10.0)


def _no_metadata(tmp_path):
    bag = make_bag(tmp_path / "n")
    (bag / "metadata.yaml").unlink()
    return bag


def _wrong_counts(tmp_path):
    bag = make_bag(tmp_path / "w")
    meta = bag / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    doc["rosbag2_bagfile_information"]["topics_with_message_count"][1]["message_count"] = 3
    meta.write_text(yaml.safe_dump(doc, sort_keys=False))
    return bag


def _missing_file(tmp_path):
    bag = make_bag(tmp_path / "f")
    (bag / "f_0.mcap").rename(bag / "other.bin")
    return bag


def _truncated(tmp_path):
    bag = make_bag(tmp_path / "t")
    data = (bag / "t_0.mcap").read_bytes()
    (bag / "t_0.mcap").write_bytes(data[: len(data) // 2])
    return bag


def _garbage(tmp_path):
    bag = make_bag(tmp_path / "g")
    (bag / "g_0.mcap").write_bytes(b"garbage" * 100)
    return bag


def _empty(tmp_path):
    with BagWriter(tmp_path / "e") as w:
        w.add_topic("/p", "sensor_msgs/msg/FluidPressure")
    return tmp_path / "e"


def _not_yaml(tmp_path):
    bag = make_bag(tmp_path / "y")
    (bag / "metadata.yaml").write_text("{{{ not yaml")
    return bag


def _future_version(tmp_path):
    bag = make_bag(tmp_path / "v")
    meta = bag / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    doc["rosbag2_bagfile_information"]["version"] = 99
    meta.write_text(yaml.safe_dump(doc, sort_keys=False))
    return bag


@pytest.mark.parametrize("make,expect", [
    (lambda p: p / "nothing", "does not exist"),
    (_no_metadata, "airbrake bag recover"),
    (_wrong_counts, "metadata.yaml says 3"),
    (_missing_file, "missing"),
    (_truncated, "truncated"),
    (_garbage, "not an MCAP file"),
    (_empty, "holds no messages"),
    (_not_yaml, "cannot read"),
    (_future_version, "version 99"),
])
def test_info_of_bad_bags(tmp_path, capsys, make, expect):
    code, _out, err = run(capsys, "bag", "info", str(make(tmp_path)))
    assert code == 1
    assert err.strip().splitlines()[-1].startswith("airbrake: error: ")
    assert expect in err, err


def _damaged_chunk(tmp_path):
    bag = make_bag(tmp_path / "c")
    from mcap.reader import make_reader
    mcap = bag / "c_0.mcap"
    with open(mcap, "rb") as handle:
        chunk = make_reader(handle).get_summary().chunk_indexes[2]
    data = bytearray(mcap.read_bytes())
    for k in range(30, 50):
        data[chunk.chunk_start_offset + chunk.chunk_length - k] ^= 0x5A
    mcap.write_bytes(bytes(data))
    return bag


def test_damage_inside_a_file(tmp_path, capsys, ros_domain_id):
    bag = _damaged_chunk(tmp_path)
    assert run(capsys, "bag", "info", str(bag))[0] == 0  # summary and indexes are intact
    code, _, err = run(capsys, "bag", "info", "--check", str(bag))
    assert code == 1 and "damaged chunk" in err and "airbrake bag recover" in err
    played = subprocess.run([sys.executable, "-m", "airbrake_ros.cli.bag", "bag", "play",
                             str(bag)], capture_output=True, text=True, timeout=30)
    assert played.returncode == 1 and "cannot read bag" in played.stderr, played.stderr
    assert "Traceback" not in played.stderr
    code, out, _ = run(capsys, "bag", "recover", str(bag))
    assert code == 0 and "1 damaged chunk(s) skipped" in out
    assert run(capsys, "bag", "info", "--check", str(bag))[0] == 0


def test_recover_then_info(tmp_path, capsys):
    bag = _truncated(tmp_path)
    (bag / "metadata.yaml").unlink()
    code, out, err = run(capsys, "bag", "recover", str(bag))
    assert code == 0, err
    assert "t_0.mcap: repaired" in out and "metadata.yaml: written" in out
    assert "recovered bag reads back" in out
    code, out, err = run(capsys, "bag", "info", str(bag))
    assert code == 0, err
    code, out, _ = run(capsys, "bag", "recover", str(bag))
    assert code == 0 and "nothing to do" in out
    # an inconsistent metadata.yaml is rebuilt from the files
    wrong = _wrong_counts(tmp_path)
    code, out, _ = run(capsys, "bag", "recover", str(wrong))
    assert code == 0 and "metadata.yaml: rewritten" in out
    assert run(capsys, "bag", "info", str(wrong))[0] == 0
    # nothing to recover
    code, _, err = run(capsys, "bag", "recover", str(_garbage(tmp_path)))
    assert code == 1 and "not an MCAP file" in err
    code, _, err = run(capsys, "bag", "recover", str(tmp_path / "nothing"))
    assert code == 1 and "does not exist" in err


def test_play_of_a_bad_bag_from_the_command_line(tmp_path, ros_domain_id):
    bag = _no_metadata(tmp_path)
    result = subprocess.run([sys.executable, "-m", "airbrake_ros.cli.bag", "bag", "play",
                             str(bag)], capture_output=True, text=True, timeout=30)
    assert result.returncode == 1
    assert "no metadata.yaml" in result.stderr and "Traceback" not in result.stderr

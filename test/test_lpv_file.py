"""The LPV model file (airbrake_ros.system.lpv_file): bit-exact round trips, atomic
writes, errors that name the file and the key."""

import os
from pathlib import Path

import numpy as np
import pytest

from airbrake_ros.core.models.lpv import LpvModel
from airbrake_ros.core.models.second_order import SecondOrderModel
from airbrake_ros.core.parameters import ParameterError
from airbrake_ros.system import atomic_file, lpv_file
from airbrake_ros.system.lpv_file import (
    LpvFormatError,
    dump_lpv,
    load_lpv,
    load_model_parameter,
    parse_lpv,
    save_lpv,
)

PAPER_FILE = Path(__file__).resolve().parents[1] / "config" / "lpv_paper.yaml"

TABLE1 = {
    2: (0.01497, 0.01529, -1.923, 0.9226),
    3: (0.01482, 0.01585, -1.912, 0.913),
    4: (0.01474, 0.01851, -1.9, 0.902),
}


@pytest.fixture(scope="module")
def paper():
    return load_lpv(PAPER_FILE)


def model(theta, p_bar):
    return SecondOrderModel(*theta, sample_time_s=0.01, operating_point_gauge_pa=p_bar * 1e5)


def three_point_lpv():
    return LpvModel(tuple(model(TABLE1[b], b) for b in (2, 3, 4)), source="test")


def awkward_lpv():
    """Floats whose printed digits would not round-trip, an odd operating point."""
    rng = np.random.default_rng(4)
    models = []
    for p in (1.5e5, 2.0e5 + 1.0 / 3.0, 4.123456789e5):
        theta = (0.01 + rng.normal() * 1e-3, 0.015 + rng.normal() * 1e-3,
                 -1.9 + rng.normal() * 1e-2, 0.9 + rng.normal() * 1e-2)
        models.append(SecondOrderModel(*theta, sample_time_s=0.1 / 3.0,
                                       operating_point_gauge_pa=p))
    meta = {"fit_percent": {"2 bar": 93.123456789012345, "nested": [1, 2.5e-17, None]},
            "note": "identified: PRBS 'inversed', 5.8 bar", "count": np.int64(7),
            "array": np.array([0.1, 0.2]), "unicode": "\u00b1 0.1 bar"}
    return LpvModel(tuple(models), source='identified "plant_sim" #1: test', metadata=meta)


def test_save_load_round_trip_is_bit_exact(tmp_path):
    m = awkward_lpv()
    path = save_lpv(m, tmp_path / "lpv.yaml", header="a header\nline two")
    back = load_lpv(path)
    assert back.models == m.models  # float ==, all fields
    for a, b in zip(back, m):
        assert [x.hex() for x in a.theta] == [x.hex() for x in b.theta]
        assert a.operating_point_gauge_pa.hex() == b.operating_point_gauge_pa.hex()
    assert back.source == m.source
    assert back.metadata["fit_percent"]["2 bar"] == 93.123456789012345
    assert back.metadata["fit_percent"]["nested"] == [1, 2.5e-17, None]
    assert back.metadata["count"] == 7 and back.metadata["array"] == [0.1, 0.2]
    assert back.metadata["unicode"] == "\u00b1 0.1 bar"
    text = path.read_text()
    assert text.startswith("# a header\n# line two\n")
    assert dump_lpv(back, header="a header\nline two") == text  # a fixed point


def test_operating_point_written_in_bar_when_exact(paper, tmp_path):
    text = dump_lpv(paper)
    assert "operating_point_gauge_bar: 2.0" in text
    assert "operating_point_gauge_pa" not in text
    odd = dump_lpv(awkward_lpv())
    assert "operating_point_gauge_bar: 2.0000033333333334" in odd  # bar * 1e5 is exact
    assert "operating_point_gauge_pa: 412345.6789" in odd  # 4.123456789 * 1e5 is not
    assert load_lpv(save_lpv(paper, tmp_path / "p.yaml")) == paper


def test_preset_file_is_what_dump_writes_apart_from_comments(paper):
    body = [ln for ln in PAPER_FILE.read_text().splitlines() if not ln.startswith("#")]
    dumped = dump_lpv(paper).splitlines()
    assert body[:dumped.index("  metadata:")] == dumped[:dumped.index("  metadata:")]


@pytest.mark.parametrize("failing", ["replace", "fsync", "dump"])
def test_failed_save_leaves_previous_file_and_no_temp(tmp_path, monkeypatch, failing):
    path = tmp_path / "lpv.yaml"
    save_lpv(three_point_lpv(), path)
    before = path.read_bytes()

    def boom(*args, **kwargs):
        raise OSError("simulated failure")

    if failing == "replace":
        monkeypatch.setattr(atomic_file.os, "replace", boom)
    elif failing == "fsync":
        monkeypatch.setattr(atomic_file.os, "fsync", boom)
    else:
        monkeypatch.setattr(lpv_file, "dump_lpv", boom)
    with pytest.raises(OSError, match="simulated failure"):
        save_lpv(awkward_lpv(), path)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["lpv.yaml"]


def test_failed_write_midway_leaves_previous_file(tmp_path, monkeypatch):
    path = tmp_path / "lpv.yaml"
    save_lpv(three_point_lpv(), path)
    before = path.read_bytes()
    real_fdopen = os.fdopen

    class HalfWriter:
        def __init__(self, stream):
            self.stream = stream

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.stream.close()

        def write(self, text):
            self.stream.write(text[: len(text) // 2])
            self.stream.flush()
            raise OSError("disk full")

    monkeypatch.setattr(atomic_file.os, "fdopen", lambda *a, **k: HalfWriter(real_fdopen(*a, **k)))
    with pytest.raises(OSError, match="disk full"):
        save_lpv(awkward_lpv(), path)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["lpv.yaml"]


def test_save_keeps_mode_of_replaced_file(tmp_path):
    path = tmp_path / "lpv.yaml"
    save_lpv(three_point_lpv(), path)
    assert path.stat().st_mode & 0o777 == 0o644
    path.chmod(0o640)
    save_lpv(three_point_lpv(), path)
    assert path.stat().st_mode & 0o777 == 0o640


def good_text():
    return dump_lpv(three_point_lpv())


@pytest.mark.parametrize("edit, key, match", [
    (lambda t: t.replace("  sample_time_s: 0.01\n", ""), "lpv_model.sample_time_s",
     "missing"),
    (lambda t: t.replace("sample_time_s: 0.01", "sample_time_s: fast"),
     "lpv_model.sample_time_s", "expected a number"),
    (lambda t: t.replace("sample_time_s: 0.01", "sample_time_s: -0.01"),
     "lpv_model.sample_time_s", "must be > 0"),
    (lambda t: t.replace("theta3: -1.912", "theta3: .nan"),
     "lpv_model.operating_points[1].theta3", "must be finite"),
    (lambda t: t.replace("theta3: -1.912", "theta_3: -1.912"),
     "lpv_model.operating_points[1].theta_3", "did you mean 'theta3'"),
    (lambda t: t.replace("      theta4: 0.902\n", ""),
     "lpv_model.operating_points[2].theta4", "missing"),
    (lambda t: t.replace("theta1: 0.01482", "theta1: [0.01482]"),
     "lpv_model.operating_points[1].theta1", "expected a number"),
    (lambda t: t.replace("operating_point_gauge_bar: 3.0", "operating_point_gauge_bar: 2.0"),
     "lpv_model.operating_points[1].operating_point_gauge_bar", "strictly increasing"),
    (lambda t: t.replace("operating_point_gauge_bar: 4.0", "operating_point_gauge_bar: 2.5"),
     "lpv_model.operating_points[2].operating_point_gauge_bar", "strictly increasing"),
    (lambda t: t.replace("operating_point_gauge_bar: 3.0", "pressure: 3.0"),
     "lpv_model.operating_points[1].operating_point_gauge_bar", "exactly one"),
    (lambda t: t.replace("unit: bar", "unit: Pa"), "lpv_model.output.unit", "must be 'bar'"),
    (lambda t: t.replace('source: "test"', "source: 12"), "lpv_model.source",
     "expected a string"),
    (lambda t: t.replace("metadata: {}", "metadata: [1]"), "lpv_model.metadata",
     "expected a mapping"),
    (lambda t: t.replace("  metadata: {}", "  metadata: {}\n  extra: 1"), "lpv_model.extra",
     "unknown key"),
    (lambda t: t.replace("lpv_model:", "lpv_modl:"), "lpv_modl", "did you mean 'lpv_model'"),
    (lambda t: t.split("  operating_points:")[0] + "  operating_points: []\n",
     "lpv_model.operating_points", "non-empty list"),
    (lambda t: "just a string\n", "lpv_model", "missing"),
    (lambda t: "lpv_model: [unclosed\n", "lpv_model", "not valid YAML"),
])
def test_bad_files_name_the_file_and_the_key(tmp_path, edit, key, match):
    good = good_text()
    bad = edit(good)
    assert bad != good, "the edit did not apply"
    path = tmp_path / "bad.yaml"
    path.write_text(bad)
    with pytest.raises(LpvFormatError, match=match) as info:
        load_lpv(path)
    assert info.value.key == key
    assert str(path) in str(info.value) and f"'{key}'" in str(info.value)


def test_parse_reads_exponents_without_sign_and_integers():
    text = good_text().replace("sample_time_s: 0.01", "sample_time_s: 1e-2").replace(
        "operating_point_gauge_bar: 2.0", "operating_point_gauge_bar: 2")
    m = parse_lpv(text)
    assert m.sample_time_s == 0.01 and m[0].operating_point_gauge_pa == 2e5
    assert m == parse_lpv(good_text())


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_lpv(tmp_path / "none.yaml")


def test_model_parameter_is_a_config_name_or_an_absolute_path(tmp_path):
    model_, path = load_model_parameter("lpv_paper.yaml")
    assert path == PAPER_FILE and model_ == load_lpv(PAPER_FILE)
    copy = save_lpv(three_point_lpv(), tmp_path / "mine.yaml")
    assert load_model_parameter(str(copy))[1] == copy
    with pytest.raises(ParameterError) as info:
        load_model_parameter(str(tmp_path / "none.yaml"))
    assert info.value.name == "lpv_model_path" and "none.yaml" in str(info.value)

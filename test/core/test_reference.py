import pytest

from airbrake_ros.core.parameters import ParameterError, build, read_params_files
from airbrake_ros.core.reference import ReferenceProfile, ScenarioParameters
from airbrake_ros.system.config import config_dir

BAR = 1e5


def profile(**kw):
    return ReferenceProfile.from_parameters(build(ScenarioParameters, kw))


def test_holds_ramps_and_sine():
    p = profile(segment_kinds=["hold", "ramp", "sine"],
                segment_values_gauge_bar=[2.0, 4.0, 3.0],
                segment_durations_s=[1.0, 2.0, 1.0],
                segment_amplitudes_bar=[0.0, 0.0, 0.5],
                segment_frequencies_hz=[0.0, 0.0, 1.0])
    assert p.duration_s == pytest.approx(4.0)
    assert p(0.5) == pytest.approx(2.0 * BAR)
    assert p(2.0) == pytest.approx(3.0 * BAR)           # half-way up the ramp from 2 to 4
    assert p(3.25) == pytest.approx(3.5 * BAR)          # sine peak a quarter period in
    assert p(10.0) == pytest.approx(p(4.0))              # holds its last value


def modulation(kind, offset=2.0, amplitude=0.5, frequency=2.0, duration=1.0):
    return profile(segment_kinds=["hold", kind], segment_values_gauge_bar=[offset, offset],
                   segment_durations_s=[1.0, duration],
                   segment_amplitudes_bar=[0.0, amplitude],
                   segment_frequencies_hz=[0.0, frequency])


def test_triangle_has_the_sines_phase_and_straight_flanks():
    p = modulation("triangle")                     # 2 Hz: one period is 0.5 s
    for tau, value in ((0.0, 2.0), (0.0625, 2.25), (0.125, 2.5), (0.25, 2.0), (0.375, 1.5),
                       (0.4375, 1.75), (0.5, 2.0), (0.625, 2.5)):
        assert p(1.0 + tau) == pytest.approx(value * BAR), tau
    sine = modulation("sine")
    for tau in (0.125, 0.375):                      # peaks and troughs coincide
        assert p(1.0 + tau) == pytest.approx(sine(1.0 + tau))


def test_square_is_offset_plus_then_minus_amplitude_each_period():
    p = modulation("square", offset=1.5, amplitude=1.0, frequency=4.0)   # period 0.25 s
    for tau, value in ((0.0, 2.5), (0.1, 2.5), (0.124, 2.5), (0.126, 0.5), (0.24, 0.5),
                       (0.26, 2.5), (0.9, 0.5)):
        assert p(1.0 + tau) == pytest.approx(value * BAR), tau
    assert p(0.5) == pytest.approx(1.5 * BAR)       # the hold before it


@pytest.mark.parametrize("kind", ["triangle", "square"])
def test_modulated_kinds_need_amplitudes_and_frequencies(kind):
    with pytest.raises(ParameterError, match="segment_amplitudes_bar"):
        build(ScenarioParameters, dict(segment_kinds=[kind], segment_values_gauge_bar=[2.0],
                                       segment_durations_s=[1.0]))


@pytest.mark.parametrize("offset,amplitude,frequency,name", [
    (0.5, 1.0, 2.0, "segment_amplitudes_bar"),      # swings below 0 bar gauge
    (19.5, 1.0, 2.0, "segment_amplitudes_bar"),     # above 20 bar
    (2.0, -0.5, 2.0, "segment_amplitudes_bar"),
    (2.0, 0.5, 0.0, "segment_frequencies_hz"),
])
def test_modulation_outside_the_range_names_the_parameter(offset, amplitude, frequency,
                                                         name):
    with pytest.raises(ParameterError, match=name):
        build(ScenarioParameters, dict(
            segment_kinds=["square"], segment_values_gauge_bar=[offset],
            segment_durations_s=[1.0], segment_amplitudes_bar=[amplitude],
            segment_frequencies_hz=[frequency]))


def test_csv_profile_interpolates(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("time_s,pressure_gauge_bar\n0,0\n1,2\n3,2\n")
    p = ReferenceProfile.from_csv(str(f))
    assert p(0.5) == pytest.approx(1.0 * BAR) and p(2.0) == pytest.approx(2.0 * BAR)
    assert p.duration_s == 3.0


@pytest.mark.parametrize("text,match", [("0,0\n0,1\n", "does not increase"),
                                        ("0,0\n1,50\n", "outside"),
                                        ("0,0\n", "at least two")])
def test_bad_csv_says_where(tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(ValueError, match=match):
        ReferenceProfile.from_csv(str(f))


@pytest.mark.parametrize("kw,name", [
    (dict(segment_kinds=["jump"], segment_values_gauge_bar=[1.0], segment_durations_s=[1.0]),
     "segment_kinds"),
    (dict(segment_kinds=["hold"], segment_values_gauge_bar=[], segment_durations_s=[1.0]),
     "segment_values_gauge_bar"),
    (dict(segment_kinds=["hold"], segment_values_gauge_bar=[1.0], segment_durations_s=[0.0]),
     "segment_durations_s"),
    (dict(segment_kinds=["sine"], segment_values_gauge_bar=[1.0], segment_durations_s=[1.0]),
     "segment_amplitudes_bar"),
])
def test_inconsistent_segments_name_the_parameter(kw, name):
    with pytest.raises(ParameterError, match=name):
        build(ScenarioParameters, kw)


@pytest.mark.parametrize("name", ["paper_steps", "complex_profile", "step_4bar"])
def test_shipped_scenarios_load(name):
    values = read_params_files([config_dir() / "scenarios" / f"{name}.yaml"],
                               "reference_generator")
    p = ReferenceProfile.from_parameters(build(ScenarioParameters, values))
    assert p.duration_s > 1.0
    assert all(0.0 <= p(t / 10) <= 5.0 * BAR for t in range(int(p.duration_s * 10)))


def test_paper_steps_has_2_3_4_bar_charges_and_releases():
    values = read_params_files([config_dir() / "scenarios" / "paper_steps.yaml"],
                               "reference_generator")
    assert [v for v in values["segment_values_gauge_bar"] if v > 0] == [2.0, 3.0, 4.0]
    assert values["segment_values_gauge_bar"][-1] == 0.0

"""Reference pressure profiles: holds (steps, staircases), ramps, modulation, CSV.

A profile is a function of scenario time t (seconds from the start of the experiment) to
a gauge pressure in pascals. It is built from a sequence of segments, each lasting
``duration_s``:

* ``hold``: the value ``value_gauge_bar`` for the whole segment (a step when it differs
  from the previous one; several holds make a staircase);
* ``ramp``: linear from the end value of the previous segment to ``value_gauge_bar``;
* ``sine``: ``value_gauge_bar + amplitude_bar * sin(2 pi frequency_hz t')``, with t' the
  time since the segment began;
* ``triangle``: the same offset, amplitude, frequency and phase as the sine, with straight
  flanks (up from the offset to the peak in the first quarter period, down to the trough
  by three quarters, back up to the offset);
* ``square``: ``value_gauge_bar + amplitude_bar`` for the first half of every period,
  ``value_gauge_bar - amplitude_bar`` for the second half (the ABS-style pressure
  modulation of a brake bench: apply, release, apply, ...).

The three modulated kinds need ``segment_amplitudes_bar`` and ``segment_frequencies_hz``
(one entry per segment, ignored for holds and ramps); their swing must stay within
[0, 20] bar gauge.

or from a CSV file of ``time_s, pressure_gauge_bar`` rows (linear interpolation between
rows). After the last segment the profile holds its final value.

The segments are given as parallel lists so that a scenario is an ordinary ROS 2 parameter
file of the ``reference_generator`` node (see ``config/scenarios/``).
"""

from __future__ import annotations

import bisect
import csv
import math
from dataclasses import dataclass

from airbrake_ros.core.parameters import ParameterError, ParameterSet, param
from airbrake_ros.core.units import PA_PER_BAR

MODULATED_KINDS = ("sine", "triangle", "square")
SEGMENT_KINDS = ("hold", "ramp") + MODULATED_KINDS


@dataclass(frozen=True)
class ScenarioParameters(ParameterSet):
    """A reference profile as ROS parameters of the reference generator."""

    segment_kinds: list = param(
        [], "kind of each segment: hold, ramp, sine, triangle or square", item=str)
    segment_values_gauge_bar: list = param(
        [], "hold value, ramp end value or modulation offset of each segment (bar gauge)")
    segment_durations_s: list = param([], "duration of each segment (s)")
    segment_amplitudes_bar: list = param(
        [], "amplitude of each sine, triangle or square segment (bar); empty when no "
        "segment is modulated")
    segment_frequencies_hz: list = param(
        [], "frequency of each sine, triangle or square segment (Hz); empty when no "
        "segment is modulated")
    csv_profile_path: str = param(
        "", "CSV of time_s,pressure_gauge_bar rows; replaces the segments when set")
    initial_value_gauge_bar: float = param(
        0.0, "value before the first segment (start of the first ramp)", low=0.0,
        high=20.0)

    def validate(self) -> None:
        if self.csv_profile_path:
            return
        n = len(self.segment_kinds)
        if n == 0:
            raise ParameterError("segment_kinds", "no segments and no csv_profile_path")
        for kind in self.segment_kinds:
            if kind not in SEGMENT_KINDS:
                raise ParameterError(
                    "segment_kinds", f"{kind!r} is not one of {', '.join(SEGMENT_KINDS)}")
        for name in ("segment_values_gauge_bar", "segment_durations_s"):
            if len(getattr(self, name)) != n:
                raise ParameterError(name, f"needs {n} entries, one per segment kind")
        if any(d <= 0.0 for d in self.segment_durations_s):
            raise ParameterError("segment_durations_s", "every duration must be > 0")
        if any(v < 0.0 or v > 20.0 for v in self.segment_values_gauge_bar):
            raise ParameterError("segment_values_gauge_bar",
                                 "values must be within [0, 20] bar gauge")
        if any(kind in MODULATED_KINDS for kind in self.segment_kinds):
            self._validate_modulation(n)

    def _validate_modulation(self, n: int) -> None:
        for name in ("segment_amplitudes_bar", "segment_frequencies_hz"):
            if len(getattr(self, name)) != n:
                raise ParameterError(
                    name, f"needs {n} entries (one per segment) when a segment is a "
                    f"{', '.join(MODULATED_KINDS)}")
        for i, kind in enumerate(self.segment_kinds):
            if kind not in MODULATED_KINDS:
                continue
            offset = self.segment_values_gauge_bar[i]
            amplitude = self.segment_amplitudes_bar[i]
            if amplitude < 0.0 or not 0.0 <= offset - amplitude <= offset + amplitude <= 20.0:
                raise ParameterError(
                    "segment_amplitudes_bar", f"segment {i} ({kind}): amplitude must be "
                    f">= 0 and the swing {offset} +/- {amplitude} bar within [0, 20]")
            if self.segment_frequencies_hz[i] <= 0.0:
                raise ParameterError(
                    "segment_frequencies_hz", f"segment {i} ({kind}): frequency must be > 0")


def _unit_wave(kind: str, cycles: float) -> float:
    """The modulation of ``kind`` in [-1, 1] after ``cycles`` periods, all three starting
    at 0 (square: at +1) and rising first."""
    if kind == "sine":
        return math.sin(2.0 * math.pi * cycles)
    phase = cycles - math.floor(cycles)
    if kind == "square":
        return 1.0 if phase < 0.5 else -1.0
    # triangle: 0 -> +1 at a quarter period, -1 at three quarters, 0 at the period's end
    return 4.0 * phase if phase < 0.25 else (2.0 - 4.0 * phase if phase < 0.75
                                             else 4.0 * phase - 4.0)


@dataclass(frozen=True)
class _Segment:
    kind: str
    start_s: float
    duration_s: float
    start_value_pa: float
    value_pa: float
    amplitude_pa: float = 0.0
    frequency_hz: float = 0.0

    def at(self, t_s: float) -> float:
        tau = t_s - self.start_s
        if self.kind == "hold":
            return self.value_pa
        if self.kind == "ramp":
            fraction = min(max(tau / self.duration_s, 0.0), 1.0)
            return self.start_value_pa + fraction * (self.value_pa - self.start_value_pa)
        return self.value_pa + self.amplitude_pa * _unit_wave(self.kind,
                                                              self.frequency_hz * tau)

    @property
    def end_value_pa(self) -> float:
        return self.at(self.start_s + self.duration_s)


def preview_times(t_s: float, period_s: float, samples: int) -> list[float]:
    """The instants of the reference preview at ``t_s`` (paper Eq. 9, R(k+1)):
    t + period, ..., t + samples * period. One definition for the reference generator and
    the offline twin, so that both evaluate the profile at the same floats."""
    return [t_s + i * period_s for i in range(1, samples + 1)]


class ReferenceProfile:
    """Gauge pressure reference r(t) in pascals; ``profile(t_s)`` evaluates it."""

    def __init__(self, segments: list[_Segment] | None = None,
                 table: tuple[list[float], list[float]] | None = None):
        self._segments = segments or []
        self._starts = [s.start_s for s in self._segments]
        self._table = table

    @classmethod
    def from_parameters(cls, p: ScenarioParameters) -> "ReferenceProfile":
        if p.csv_profile_path:
            return cls.from_csv(p.csv_profile_path)
        segments = []
        start = 0.0
        previous = p.initial_value_gauge_bar * PA_PER_BAR
        for i, kind in enumerate(p.segment_kinds):
            modulated = kind in MODULATED_KINDS
            amplitude = p.segment_amplitudes_bar[i] if modulated else 0.0
            frequency = p.segment_frequencies_hz[i] if modulated else 0.0
            seg = _Segment(kind=kind, start_s=start, duration_s=p.segment_durations_s[i],
                           start_value_pa=previous,
                           value_pa=p.segment_values_gauge_bar[i] * PA_PER_BAR,
                           amplitude_pa=amplitude * PA_PER_BAR, frequency_hz=frequency)
            segments.append(seg)
            start += seg.duration_s
            previous = seg.end_value_pa
        return cls(segments=segments)

    @classmethod
    def from_csv(cls, path: str) -> "ReferenceProfile":
        times: list[float] = []
        values: list[float] = []
        with open(path, newline="", encoding="utf-8") as stream:
            for line_no, row in enumerate(csv.reader(stream), start=1):
                if not row or row[0].strip().startswith("#"):
                    continue
                try:
                    t, v = float(row[0]), float(row[1])
                except (ValueError, IndexError):
                    if line_no == 1:
                        continue  # header row
                    raise ValueError(
                        f"{path}:{line_no}: expected 'time_s,pressure_gauge_bar', got {row}")
                if times and t <= times[-1]:
                    raise ValueError(f"{path}:{line_no}: time {t} does not increase")
                if not (math.isfinite(v) and 0.0 <= v <= 20.0):
                    raise ValueError(f"{path}:{line_no}: pressure {v} bar outside [0, 20]")
                times.append(t)
                values.append(v * PA_PER_BAR)
        if len(times) < 2:
            raise ValueError(f"{path}: a CSV profile needs at least two rows")
        return cls(table=(times, values))

    @property
    def duration_s(self) -> float:
        if self._table is not None:
            return self._table[0][-1]
        last = self._segments[-1]
        return last.start_s + last.duration_s

    def __call__(self, t_s: float) -> float:
        if self._table is not None:
            times, values = self._table
            if t_s <= times[0]:
                return values[0]
            if t_s >= times[-1]:
                return values[-1]
            i = bisect.bisect_right(times, t_s)
            t0, t1 = times[i - 1], times[i]
            return values[i - 1] + (t_s - t0) / (t1 - t0) * (values[i] - values[i - 1])
        if t_s < 0.0:
            return self._segments[0].start_value_pa
        i = bisect.bisect_right(self._starts, t_s) - 1
        return self._segments[min(i, len(self._segments) - 1)].at(
            min(t_s, self.duration_s))

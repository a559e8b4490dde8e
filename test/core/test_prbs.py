import numpy as np
import pytest

from airbrake_ros.core.parameters import ParameterError, build
from airbrake_ros.core.ident.prbs import (PRIMITIVE_TAPS, PrbsParameters, PrbsSignal, hold,
                                    mls_bits, sequence)


@pytest.mark.parametrize("order", sorted(o for o in PRIMITIVE_TAPS if o <= 20))
def test_every_order_has_full_period_and_balance(order):
    bits = mls_bits(order)
    n = (1 << order) - 1
    assert bits.size == n
    assert int(bits.sum()) == 1 << (order - 1)  # 2^(n-1) ones, one zero fewer
    if order <= 16:
        # maximal: the sequence does not repeat within its period (no shorter period)
        for d in (p for p in range(1, n) if n % p == 0):
            assert not np.array_equal(bits, np.roll(bits, d)), d


@pytest.mark.parametrize("order", [3, 5, 7, 10, 12])
def test_two_valued_circular_autocorrelation(order):
    s = sequence(order, 1.0, variant="mls")
    n = s.size
    spectrum = np.fft.fft(s)
    r = np.real(np.fft.ifft(spectrum * np.conj(spectrum)))
    assert r[0] == pytest.approx(n)
    np.testing.assert_allclose(r[1:], -1.0, atol=1e-9)


def test_seeds_give_circular_shifts():
    a, b = mls_bits(7, 1), mls_bits(7, 45)
    assert any(np.array_equal(a, np.roll(b, d)) for d in range(a.size))


@pytest.mark.parametrize("variant", ["negated_repeat", "inverse_repeat"])
def test_inversed_variants_are_antiperiodic_and_zero_mean(variant):
    s = sequence(6, 0.8, variant=variant)
    n = (1 << 6) - 1
    assert s.size == 2 * n
    np.testing.assert_allclose(s[n:], -s[:n])
    assert abs(s.sum()) < 1e-12
    assert set(np.unique(s)) == {-0.8, 0.8}


def test_inverse_repeat_is_flat_over_the_odd_harmonics_negated_repeat_is_not():
    n = (1 << 8) - 1

    def odd_harmonic_power(variant):
        s = sequence(8, 1.0, variant=variant)
        power = np.abs(np.fft.rfft(s)) ** 2 / s.size
        assert np.all(power[0::2] < 1e-9)  # only odd harmonics of the 2N period
        return power[1:n:2]  # odd harmonics below the Nyquist frequency

    irs = odd_harmonic_power("inverse_repeat")
    np.testing.assert_allclose(irs, 2 * (n + 1) / n, rtol=1e-9)
    nr = odd_harmonic_power("negated_repeat")
    assert nr.max() / nr.min() > 100


def test_multirate_hold_and_signal():
    p = build(PrbsParameters, {"prbs_order": 4, "prbs_magnitude": 0.5,
                               "prbs_variant": "mls"})
    assert p.hold_samples == 12
    sig = PrbsSignal(p)
    held = hold(sequence(4, 0.5, variant="mls"), 12)
    assert sig.period_samples == held.size == 15 * 12
    assert [sig(k) for k in range(2 * held.size)] == list(held) * 2
    assert sig.period_s == pytest.approx(1.8)


@pytest.mark.parametrize("values,name", [({"prbs_period_s": 0.125}, "prbs_period_s"),
                                         ({"prbs_order": 30}, "prbs_order"),
                                         ({"prbs_magnitude": 0.0}, "prbs_magnitude"),
                                         ({"prbs_order": 3, "prbs_seed": 9}, "prbs_seed")])
def test_bad_prbs_parameters_name_the_parameter(values, name):
    with pytest.raises(ParameterError, match=name):
        build(PrbsParameters, values)


def test_bad_arguments():
    with pytest.raises(ValueError, match="order"):
        mls_bits(1)
    with pytest.raises(ValueError, match="seed"):
        mls_bits(4, 0)
    with pytest.raises(ValueError, match="variant"):
        sequence(4, variant="gold")

"""Exploration noise: the coloured sequence's spectrum, pink noise's per-episode draws and resume."""

import numpy as np
import pytest

from comfort_irl.agents.noise import ExplorationNoise, coloured_sequence


def _slope(x: np.ndarray) -> float:
    """The log-log slope of the mean periodogram over the middle frequencies."""
    p = np.mean(np.abs(np.fft.rfft(x, axis=-1)) ** 2, axis=0)[1:]
    f = np.fft.rfftfreq(x.shape[-1])[1:]
    keep = slice(len(f) // 50, len(f) // 2)
    return float(np.polyfit(np.log(f[keep]), np.log(p[keep]), 1)[0])


@pytest.mark.parametrize("beta", [0.0, 1.0, 2.0])
def test_coloured_sequence_has_the_asked_spectrum_and_unit_std(beta):
    x = coloured_sequence(np.random.default_rng(0), 2048, beta, (64,))
    assert x.shape == (64, 2048)
    # tol: rounding: each sequence is divided by its own std, so it is 1 to a few ulps
    np.testing.assert_allclose(x.std(axis=-1), 1.0, rtol=1e-12)
    # tol: statistics: 64 periodograms of 2048 points, the fitted slope's spread measured 0.02-0.05 over seeds
    assert _slope(x) == pytest.approx(-beta, abs=0.15)


def test_pink_noise_is_correlated_in_time_and_resumes_from_the_generator():
    a = ExplorationNoise("pink", 3, 1, sigma=0.2, horizon=500)
    rng = np.random.default_rng(5)
    xs = np.stack([a.sample(rng) for _ in range(500)])[:, :, 0]
    # tol: rounding: one whole unit-std sequence per car, times σ
    assert xs.shape == (500, 3) and xs.std(axis=0) == pytest.approx(0.2, rel=1e-9)
    # consecutive values are close (long excursions), unlike white noise
    assert np.corrcoef(xs[:-1, 0], xs[1:, 0])[0, 1] > 0.5
    # a checkpoint is written after a reset of every car: the generator alone resumes the noise
    a.reset()
    state = rng.bit_generator.state
    b = ExplorationNoise("pink", 3, 1, sigma=0.2, horizon=500)
    rng_b = np.random.default_rng(0)
    rng_b.bit_generator.state = state
    for _ in range(20):
        np.testing.assert_array_equal(a.sample(rng), b.sample(rng_b))
    # a car whose episode ends draws a new sequence; the others go on with theirs
    before = a._seq.copy()
    a.reset(np.array([False, True, False]))
    a.sample(rng)
    assert np.array_equal(a._seq[0], before[0]) and not np.array_equal(a._seq[1], before[1])


def test_unknown_noise_kind_is_refused():
    with pytest.raises(ValueError, match="pink"):
        ExplorationNoise("brown", 1, 1, 0.1)

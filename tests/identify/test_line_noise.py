"""The line loss's noise level beside each harmonic reads white noise at its own level, on
average, whatever the number of periodogram bins it reads it from, and leaves a strong
unmodelled line out."""

import math

import numpy as np
import pytest

from identify.losses._lines import CLIP, LineSettings, clipped_mean_level, precompute_lines


def test_clipped_mean_of_exponentials_is_unbiased():
    """Over 20,000 sets of 6 unit exponentials the clipped mean averages 1 within 4 of its
    standard errors, where the median over ln 2 averages 1.13."""
    rng = np.random.default_rng(0)
    draws = rng.exponential(size=(20_000, 6, 3))
    levels = np.array([clipped_mean_level(d) for d in draws])
    se = levels.std() / math.sqrt(levels.size)
    assert abs(levels.mean() - 1.0) < 4 * se, (levels.mean(), se)
    median = np.median(draws, axis=1) / math.log(2.0)
    assert median.mean() > 1.1


def test_a_line_among_the_bins_is_left_out():
    """Two bins 1000 times the noise among 30: the level read is the noise's within the
    scatter of 28 exponentials, where the plain mean would be 60 times it."""
    rng = np.random.default_rng(1)
    bins = rng.exponential(size=(30, 3))
    bins[10:12] = 1000.0
    level = clipped_mean_level(bins)
    assert np.all(np.abs(level - 1.0) < 4 / math.sqrt(28)), level
    assert CLIP * level.max() < 1000.0


@pytest.mark.parametrize(
    ("fs", "duration", "halfwidth_hz"),
    [(50.0, 40.0, None), (50.0, 40.0, 0.15), (100.0, 80.0, None)],
)
def test_white_noise_reads_its_own_level_on_average(fs, duration, halfwidth_hz):
    """Over 100 noise-only records the mean of the noise PSD read beside the step harmonics
    is the noise's PSD ``2 s^2 / fs`` within 4 standard errors of the mean (a median of the
    6 bins of a 0.15-Hz window over ln 2 reads 13 % high, the correlation of the taper's
    neighbouring bins a few percent more)."""
    n, s, rate = int(fs * duration), 0.02, 0.5917
    settings = LineSettings(step_rate_hz=rate, noise_halfwidth_hz=halfwidth_hz)
    rng = np.random.default_rng(7)
    ratio = np.array(
        [
            np.asarray(
                precompute_lines(rng.standard_normal((n, 3)) * s, fs, rate, settings).noise_psd
            )
            / (2 * s**2 / fs)
            for _ in range(100)
        ]
    )
    # The harmonics and axes of one record are close to independent (distinct bins, axes).
    se = ratio.std() / math.sqrt(ratio.size)
    assert abs(ratio.mean() - 1.0) < 4 * se, (ratio.mean(), se)

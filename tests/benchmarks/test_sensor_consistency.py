"""benchmarks.sensor_consistency and ff_gym.consistency: the chi-square bounds against
scipy's, the normalized error, the Allan deviation recovering a known white-noise density
and random walk, the per-index shares catching an overconfident filter, one real episode's
series, a short stationary log's figure at its stated size, and the docs' blocks."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from figure_support import Drawn, colour_count, expected_size, pdf_size_in, png_size, record_drawn
from scipy.stats import chi2

from benchmarks import publish
from benchmarks import sensor_consistency as bench
from ff_gym.consistency import average_bounds, normalized_error
from ff_gym.files import strict_json
from ff_gym.params import load_platform

RATE_HZ = 100.0


def test_average_bounds_are_scipys_chi_square_quantiles_over_the_count():
    low, high = average_bounds(5, 100)
    assert (low, high) == pytest.approx(chi2.ppf([0.025, 0.975], 500) / 100, rel=1e-12)
    counts = np.array([1, 7, 30])
    low, high = average_bounds(3, counts, 0.9)
    np.testing.assert_allclose(low, chi2.ppf(0.05, 3 * counts) / counts, rtol=1e-12)
    np.testing.assert_allclose(high, chi2.ppf(0.95, 3 * counts) / counts, rtol=1e-12)
    assert np.all(np.diff(high - low) < 0)  # more samples, a narrower interval
    for bad in ((0, 10, 0.95), (3, 0, 0.95), (3, 10, 1.0)):
        with pytest.raises(ValueError, match="average_bounds needs"):
            average_bounds(*bad)


def test_normalized_error_is_e_p_inverse_e_one_and_batched():
    covariance = np.array([[4.0, 1.0], [1.0, 2.0]])
    error = np.array([1.0, -2.0])
    expected = error @ np.linalg.inv(covariance) @ error
    assert float(normalized_error(error, covariance)) == pytest.approx(expected)
    batch = normalized_error(np.stack([error, 2 * error]), np.stack([covariance, covariance]))
    np.testing.assert_allclose(batch, [expected, 4 * expected])


def test_allan_deviation_recovers_a_known_white_noise_density_and_random_walk():
    """Synthetic samples of 4000 s at 100 Hz: white noise of density N alone reads N at
    1 s within 4 sigma of its cluster scatter (4000 clusters); with a random walk K added,
    the fit recovers both (K within 3 sigma of the scatter at the longest cluster time)."""
    rng = np.random.default_rng(11)
    count, density, walk = 400_000, 1e-3, 2e-4  # crossover sqrt(3) N / K: 8.7 s
    white = density * math.sqrt(RATE_HZ) * rng.standard_normal(count)
    at_1s = bench.allan_deviation(white, RATE_HZ, np.array([100]))[0]
    assert abs(at_1s / density - 1) < 4 * bench.cluster_scatter(count / RATE_HZ)
    steps = walk * math.sqrt(1.0 / RATE_HZ) * rng.standard_normal(count)
    sizes = bench.cluster_sizes(count)
    assert sizes[0] == 1 and sizes[-1] == count // bench.MIN_CLUSTERS
    deviations = bench.allan_deviation(white + np.cumsum(steps), RATE_HZ, sizes)
    n_fit, k_fit = bench.fit_noise(sizes / RATE_HZ, deviations, count / RATE_HZ)
    assert abs(n_fit / density - 1) < 0.02
    assert abs(k_fit / walk - 1) < 3 * bench.cluster_scatter(bench.MIN_CLUSTERS)
    with pytest.raises(ValueError, match="allan_deviation needs"):
        bench.allan_deviation(white[:10], RATE_HZ, np.array([4]))


def test_the_shares_catch_an_overconfident_filter():
    """Chi-square(5) NEES of 40 consistent episodes of unequal length: most steps'
    means inside, judged consistent; the same errors against covariances a quarter as
    large: nearly none, overconfident; four times as large: conservative."""
    rng = np.random.default_rng(3)
    series = [rng.chisquare(5, 200 + 10 * k).tolist() for k in range(40)]
    shares = bench.per_index(series, 5)
    assert shares["indices"] == 590 and shares["episodes_min"] == 1
    assert shares["share_inside"] > 0.9
    over = bench.per_index([[4 * v for v in s] for s in series], 5)
    assert over["share_above"] > 0.95
    under = bench.per_index([[v / 4 for v in s] for s in series], 5)
    assert bench._side(shares) == "consistent"
    assert bench._side(over).startswith("overconfident")
    assert bench._side(under).startswith("conservative")
    records = [{"success": True, "nees": s, "nis": s[:3]} for s in series]
    summary = bench.case_summary([*records, {"success": False, "nees": []}])
    assert (summary["episodes"], summary["flown"], summary["nis_count"]) == (41, 40, 120)
    low, high = summary["nees_time_average_bounds"]
    assert low <= summary["nees_time_average"] <= high


def test_an_episode_gives_a_nees_per_step_and_a_nis_per_pose(tmp_path):
    setting = bench.case_setting(100.0, 0.0)
    platform = bench.navigation.write_variant(tmp_path, setting)
    record = bench.episode(str(platform), bench.SEED)
    nees, nis = np.array(record["nees"]), np.array(record["nis"])
    assert record["success"] and len(nees) > 100
    assert np.all(np.isfinite(nees)) and np.all(nees >= 0)
    assert len(nis) == len(nees) - 1  # a pose every step but the reset's
    assert record["nis_rows"] == list(range(1, len(nees)))
    assert 1.0 < nees.mean() < 15.0 and 1.0 < nis.mean() < 6.0  # chi-square(5), (3): ~5, ~3


def test_a_short_log_fits_its_white_noise_and_draws_the_figure(tmp_path, monkeypatch):
    """0.1 h at rest: every channel's N within 5% (360 clusters at 1 s); the figure a PNG
    and a PDF of its stated size, its text legible, its legends what it draws; the
    results' blocks render."""
    drawn = record_drawn(monkeypatch)
    log = bench.allan_log(str(bench.IMU_FILE), 0.1, bench.SEED + 1)
    for channel in log["channels"].values():
        assert abs(channel["noise_density_ratio"] - 1) < 0.05
    params = load_platform(bench.IMU_FILE)
    png, pdf = bench.allan_figure(params, log, tmp_path / "allan_deviation")
    assert png_size(png) == expected_size("allan_deviation")
    assert pdf_size_in(pdf) == pytest.approx(
        bench.style.FIGURE_SIZES_IN["allan_deviation"], abs=0.01
    )
    assert colour_count(png) > 50
    (figure,) = drawn
    assert isinstance(figure, Drawn) and min(figure.font_sizes_pt) >= 7.0
    assert max(figure.font_sizes_pt) <= 9.0
    assert len(figure.legends) == 2
    for labels, expected in figure.legends:
        assert set(labels) == expected
    results = {
        "episodes": 1,
        "seed": bench.SEED,
        "workers": 1,
        "wall_s": 1.0,
        "stack": "paper",
        "compared": list(bench.COMPARED),
        "probability": bench.PROBABILITY,
        "cases": [],
        "allan": {
            "logs": 1,
            "hours": 0.1,
            "log_seeds": [bench.SEED + 1],
            "min_clusters": bench.MIN_CLUSTERS,
            "n_bound": bench.N_BOUND,
            "k_bound": bench.K_BOUND,
            "channels": bench.allan_summary(params, [log], 0.1),
        },
    }
    record = publish.record("sensor_consistency", json.loads(json.dumps(strict_json(results))))
    table = bench.allan_table(record).splitlines()
    assert len(table) == 2 + 2 + len(bench.CHANNELS) and table[-3].startswith("| gyro |")
    assert bench.consistency_table(record).splitlines()[-1].startswith("|---|")

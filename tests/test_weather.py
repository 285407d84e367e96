"""The paper's weather schedule, label rule and the visual effects."""

import numpy as np
import pytest

from colalib.sim import weather


def test_first_interval_is_w0():
    t = np.array([0.0, 0.3, 0.999])
    assert np.allclose(weather.W(t, 37.0, 1.0), 37.0)
    assert np.allclose(weather.W([0.0, 0.6], -150.0, 0.7), -150.0)


def test_w_formula_after_first_interval():
    # k = 1, dT = 1, W0 = 0: 25/12 * |1.3 - 125| - 150
    assert weather.W(1.5, 0.0, 1.0) == pytest.approx(25 / 12 * 123.7 - 150)
    # dT = 0.5, t = 1.2 -> k = 2 -> 1.3 * 2 * 0.5 = 1.3, the same value
    assert weather.W(1.2, 0.0, 0.5) == pytest.approx(25 / 12 * 123.7 - 150)
    # Mod wraps at 250: W0 = 100, k = 120 -> Mod(256, 250) = 6 -> |6 - 125| = 119
    assert weather.W(120.2, 100.0, 1.0) == pytest.approx(25 / 12 * 119 - 150)
    # Interval boundaries belong to the next interval.
    assert weather.W(2.0, 0.0, 1.0) == pytest.approx(25 / 12 * abs(2.6 - 125) - 150)


def test_range_of_w():
    t = np.arange(0, 400, 0.05)
    for w0 in (-150, -20, 100):
        w = weather.W(t, w0, 1.0)
        assert w.min() >= -150 - 1e-9 and w.max() <= 125 * 25 / 12 - 150 + 1e-9


def test_rising_interval():
    # W0 = 0, k = 163: Mod = 211.9 (above 125, so W rises with k); W = 25/12 * 86.9 - 150 = 31.0417
    z = weather.mode_at(163.5, 0.0, 1.0)
    w = 25 / 12 * 86.9 - 150
    assert weather.d_offset(163.5, 0.0, 1.0) == -10.0
    np.testing.assert_allclose(z, [w + 40, w, w - 10])


def test_falling_interval():
    # W0 = 0, k = 60: Mod = 78 (below 125, so W falls); W = 25/12 * 47 - 150 = -52.083
    z = weather.mode_at(60.5, 0.0, 1.0)
    w = 25 / 12 * 47 - 150
    assert weather.d_offset(60.5, 0.0, 1.0) == 90.0
    np.testing.assert_allclose(z, [0.0, 0.0, w + 90])


def test_clips():
    # W0 = 0, k = 1: W = 107.7 falling next -> clouds 90, rain 80, puddles 75 (all clipped)
    np.testing.assert_allclose(weather.mode_at(1.5, 0.0, 1.0), [90.0, 80.0, 75.0])
    # First interval, W0 = 0, W rises over it (W(1) = 107.7 >= 0): d = -10 -> puddles clip at 0
    np.testing.assert_allclose(weather.mode_at(0.5, 0.0, 1.0), [40.0, 0.0, 0.0])
    np.testing.assert_allclose(weather.mode_at(0.0, -150.0, 1.0), [0.0, 0.0, 0.0])


def test_vectorized_shape():
    t = np.linspace(0, 60, 1201)
    z = weather.mode_at(t, 10.0, 1.0)
    assert z.shape == (1201, 3)
    for i in (0, 500, 1200):
        np.testing.assert_allclose(z[i], weather.mode_at(t[i], 10.0, 1.0))


def test_sample_w0_seeded():
    a = [weather.sample_w0(np.random.default_rng(3)) for _ in range(2)]
    assert a[0] == a[1] and -150 <= a[0] <= 100


def test_bad_delta_t():
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match="delta_t"):
            weather.W(1.0, 0.0, bad)
    with pytest.raises(ValueError, match="t must be"):
        weather.W(-1.0, 0.0, 1.0)


def test_label_rule():
    assert weather.label(weather.Z_CLOUDY) == 0
    assert weather.label(weather.Z_RAINY) == 1
    midpoint = (weather.Z_CLOUDY + weather.Z_RAINY) / 2
    assert weather.label(midpoint) == 0  # ties are not "closer to rainy"
    assert weather.label(midpoint + [0, 0.01, 0.01]) == 1
    assert weather.label(midpoint - [0, 0.01, 0.01]) == 0
    np.testing.assert_array_equal(weather.label(np.stack([weather.Z_CLOUDY, weather.Z_RAINY])), [0, 1])
    with pytest.raises(ValueError, match="3 entries"):
        weather.label([1, 2])


def _scene(seed=0):
    rng = np.random.default_rng(seed)
    frame = rng.integers(60, 200, (80, 80, 3), dtype=np.uint8)
    frame[40:, 38:42] = 240  # a bright lane marking
    dist = np.linspace(150, 2, 80, dtype=np.float32)[:, None]
    noise = rng.integers(0, 256, (80, 80)).astype(np.uint8)
    return frame, dist, noise


def test_apply_weather_deterministic_and_continuous():
    frame, dist, noise = _scene()
    z = np.array([60.0, 20.0, 30.0])
    a = weather.apply_weather(frame, z, dist, noise)
    b = weather.apply_weather(frame, z, dist, noise)
    np.testing.assert_array_equal(a, b)
    c = weather.apply_weather(frame, z + 0.05, dist, noise)
    assert np.abs(a.astype(int) - c).max() <= 3
    assert a.dtype == np.uint8 and a.shape == frame.shape


def test_rain_hides_markings():
    frame, dist, noise = _scene()
    clear = weather.apply_weather(frame, weather.Z_CLOUDY, dist, noise).astype(float)
    rainy = weather.apply_weather(frame, weather.Z_RAINY, dist, noise).astype(float)

    def contrast(img):  # marking vs neighbouring asphalt, near field
        return img[60:, 38:42].mean() - np.concatenate([img[60:, 30:36], img[60:, 44:50]], axis=1).mean()

    assert contrast(rainy) < 0.5 * contrast(clear)


def test_effect_strengths():
    assert weather.intensities([0, 0, 0]) == (0.0, 0.0, 0.0)
    s_c, s_r, s_p = weather.intensities(weather.Z_RAINY)
    assert s_r > 0.8 and 0.6 < s_p < 0.7 and s_c == pytest.approx(80 / 90)
    assert weather.wetness(weather.Z_CLOUDY) == 0.0 and weather.wetness(weather.Z_RAINY) == 1.0
    assert weather.visibility_m(weather.Z_RAINY) < 0.2 * weather.visibility_m(weather.Z_CLOUDY)


def test_z_of_is_the_schedules_z_elementwise():
    """Against a hand-written loop over scalars: clouds W + 40, rain W, puddles W + d, each clipped."""
    rng = np.random.default_rng(0)
    w, d = rng.uniform(-160, 120, 500), rng.choice([-10.0, 90.0], 500)
    want = np.array([[min(max(a + 40, 0), 90), min(max(a, 0), 80), min(max(a + b, 0), 75)] for a, b in zip(w, d)])
    np.testing.assert_array_equal(weather.z_of(w, d), want)
    assert weather.z_of(20.0, -10.0).tolist() == [60.0, 20.0, 10.0]


def test_the_mode_coordinate_projects_on_the_segment_between_the_modes_and_splits_it_at_the_label():
    assert weather.mode_coordinate(weather.Z_CLOUDY) == 0.0 and weather.mode_coordinate(weather.Z_RAINY) == 1.0
    assert weather.mode_coordinate([0.0, 17.0, 0.0]) == pytest.approx(30 * 17 / 3400)  # hand: (30 r + 50 p) / 3400
    zs = np.random.default_rng(1).uniform(0, 1, (4000, 3)) * weather.Z_MAX
    np.testing.assert_array_equal(weather.mode_coordinate(zs) > 0.5, weather.label(zs) == 1)
    with pytest.raises(ValueError, match="3 entries"):
        weather.mode_coordinate([1.0, 2.0])


def test_the_mode_wetness_is_dry_under_the_cloudy_label_and_ramps_to_one_at_z_r():
    zs = np.random.default_rng(2).uniform(0, 1, (3000, 3)) * weather.Z_MAX
    wet = np.array([weather.wetness(z, "mode") for z in zs])
    c = weather.mode_coordinate(zs)
    assert np.all(wet[weather.label(zs) == 0] == 0.0)
    np.testing.assert_allclose(wet, np.clip(2 * c - 1, 0, 1), rtol=0, atol=1e-12)
    mid = 0.5 * (weather.Z_CLOUDY + weather.Z_RAINY)  # on the boundary: dry; three quarters of the way: half wet
    assert weather.wetness(mid, "mode") == pytest.approx(0.0, abs=1e-12)
    assert weather.wetness(0.25 * weather.Z_CLOUDY + 0.75 * weather.Z_RAINY, "mode") == pytest.approx(0.5)
    assert weather.wetness(weather.Z_RAINY, "mode") == 1.0 and weather.wetness(weather.Z_MAX, "mode") == 1.0
    # the rain model of the earlier worlds, by hand at W(t)'s cloudy-labelled (67, 27, 17): 0.6 27/30 + 0.4 17/50
    assert weather.wetness([67.0, 27.0, 17.0]) == pytest.approx(0.676) and weather.label([67.0, 27.0, 17.0]) == 0
    with pytest.raises(ValueError, match="'rain', 'mode'"):
        weather.wetness(weather.Z_RAINY, "puddles")


def _schedule_region_mass(want: int) -> tuple[float, float]:
    """Dense reference of a region's draws off the mode: over a fine grid of W in [-150, W_MAX] and both lags,
    the share of the region's weathers that are clear (z = 0) and the mean wetness of the region's weathers."""
    w = np.linspace(weather.W0_RANGE[0], weather.W_MAX, 200_001)
    zs = np.concatenate([np.stack([np.clip(w + 40, 0, 90), np.clip(w, 0, 80), np.clip(w + d, 0, 75)], -1)
                         for d in (-10.0, 90.0)])
    zs = zs[weather.label(zs) == want]
    wet = 0.6 * zs[:, 1] / 30 + 0.4 * zs[:, 2] / 50
    return float(np.all(zs == 0, axis=1).mean()), float(np.clip(wet, 0, 1).mean())


@pytest.mark.parametrize("region", list(weather.REGIONS))
def test_a_regions_weathers_are_its_mode_half_the_time_else_the_schedules_under_its_label(region):
    want = weather.REGIONS[region]
    mode = weather.Z_RAINY if want else weather.Z_CLOUDY
    rng = np.random.default_rng(3)
    zs = np.stack([weather.region_z(region, rng) for _ in range(6000)])
    assert np.all(weather.label(zs) == want)
    at_mode = np.all(zs == mode, axis=1)
    assert abs(at_mode.mean() - weather.REGION_MODE_SHARE) < 0.03  # binomial sd 0.0065
    off = zs[~at_mode]
    clear, wet = _schedule_region_mass(want)
    n = len(off)
    assert abs(np.all(off == 0, axis=1).mean() - clear) < 4 * np.sqrt(clear * (1 - clear) / n) + 1e-9
    assert abs(np.mean([weather.wetness(z) for z in off]) - wet) < 0.03
    assert np.all(weather.label(off) == want) and len({tuple(z) for z in off}) > 100  # a spread, not one point


def test_an_unknown_region_names_the_choices():
    with pytest.raises(ValueError, match="cloudy_region"):
        weather.region_z("foggy_region", np.random.default_rng(0))

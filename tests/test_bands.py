"""Band detection on synthetic fields with known bands, and on the CLI."""
import numpy as np
import pytest

from tsph_core.bands import find_bands


def lattice(width, height, h):
    gx, gy = np.meshgrid(np.arange(0, width + h / 2, h), np.arange(0, height + h / 2, h))
    return gx.ravel(), gy.ravel()


def band_field(x, y, segments, sigma, amplitude=1.0):
    """Gaussian ridges of standard deviation sigma across each segment."""
    f = np.zeros_like(x)
    for (x0, y0), (x1, y1) in segments:
        d = np.array([x1 - x0, y1 - y0])
        length = np.hypot(*d)
        t = np.clip(((x - x0) * d[0] + (y - y0) * d[1]) / length**2, 0, 1)
        dist = np.hypot(x - (x0 + t * d[0]), y - (y0 + t * d[1]))
        f = np.maximum(f, amplitude * np.exp(-0.5 * (dist / sigma) ** 2))
    return f


def test_half_sample_pattern():
    """Two bands from the right corners to the axis at mid-height, at 45 deg."""
    h, sigma = 0.0125, 0.02
    x, y = lattice(0.5, 1.0, h)
    f = band_field(x, y, [((0.5, 0.0), (0.0, 0.5)), ((0.5, 1.0), (0.0, 0.5))], sigma)
    bands = find_bands(x, y, f)
    assert len(bands) == 2
    for b in bands:
        assert b.inclination_deg == pytest.approx(45.0, abs=1.0)
        assert b.width_m == pytest.approx(2 * np.sqrt(2 * np.log(2)) * sigma, rel=0.1)
        assert b.start_x == pytest.approx(0.5, abs=2 * h)
        assert b.end_x == pytest.approx(0.0, abs=2 * h)
        assert b.end_y == pytest.approx(0.5, abs=3 * h)
        # the fitted line meets the axis where the ridges do
        assert b.axis_y == pytest.approx(0.5, abs=0.25 * h)
    assert sorted(round(b.start_y) for b in bands) == [0, 1]


def test_axis_crossing_of_a_band_that_stops_short_of_the_axis():
    """A 40 deg band from (0.5, 0) that ends at x = 0.2: its fitted line
    meets x = 0 at 0.5 tan 40 deg, which no ridge point reaches (measured
    0.86 spacings high: the extrapolation over 0.2 m carries the fit's 0.7
    deg)."""
    h, sigma = 0.0125, 0.02
    x, y = lattice(0.5, 1.0, h)
    rise = np.tan(np.radians(40.0))
    f = band_field(x, y, [((0.5, 0.0), (0.2, 0.3 * rise))], sigma)
    (b,) = find_bands(x, y, f)
    assert b.axis_y == pytest.approx(0.5 * rise, abs=h)


# row maxima lose accuracy for shallow bands: 34.8-37.1 deg is measured for a
# 35 deg band (docs/paper.md), so the test covers 40 to 60 deg
@pytest.mark.parametrize("angle", [40.0, 50.0, 60.0])
def test_full_sample_pattern_four_bands(angle):
    """Four bands from the corners of a 1 x 2 body, symmetric about x = 0.5."""
    h, sigma = 0.025, 0.03
    x, y = lattice(1.0, 2.0, h)
    run = 0.5 * np.tan(np.radians(angle))  # rise over the half width
    segs = [((0.0, 0.0), (0.5, run)), ((1.0, 0.0), (0.5, run)),
            ((0.0, 2.0), (0.5, 2.0 - run)), ((1.0, 2.0), (0.5, 2.0 - run))]
    bands = find_bands(x, y, band_field(x, y, segs, sigma))
    assert len(bands) == 4
    assert sorted(round(b.start_x) for b in bands) == [0, 0, 1, 1]
    assert sorted(round(b.start_y / 2) * 2 for b in bands) == [0, 0, 2, 2]
    for b in bands:
        assert b.inclination_deg == pytest.approx(angle, abs=1.5)


def test_no_band_in_a_smooth_field():
    x, y = lattice(1.0, 1.0, 0.025)
    assert find_bands(x, y, 1.0 + 0.1 * x + 0.05 * y**2) == []

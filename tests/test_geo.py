"""Local metric frames."""

import numpy as np

from fpkit.geo import LocalFrame


def test_round_trip_and_distances():
    f = LocalFrame(43.2609, -79.9192)
    x = np.array([0.0, 120.5, -800.0, 2500.0])
    y = np.array([0.0, -40.25, 1500.0, -2500.0])
    lat, lon = f.to_latlon(x, y)
    x2, y2 = f.to_xy(lat, lon)
    assert np.abs(x2 - x).max() < 1e-6 and np.abs(y2 - y).max() < 1e-6
    # 0.001 degree of latitude here is 111.1 m (WGS 84 meridian arc)
    xx, yy = f.to_xy(43.2619, -79.9192)
    assert abs(xx) < 1e-3 and abs(yy - 111.08) < 0.05
    np.testing.assert_allclose(f.to_xy(43.2609, -79.9192), (0.0, 0.0), atol=1e-9)

"""ENU metres about a geodetic origin <-> WGS-84 latitude, longitude, altitude."""

from __future__ import annotations

import numpy as np

_A_M = 6378137.0
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)


def _ecef(lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = _A_M / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    return np.array([
        (n + alt_m) * np.cos(lat) * np.cos(lon),
        (n + alt_m) * np.cos(lat) * np.sin(lon),
        (n * (1.0 - _E2) + alt_m) * np.sin(lat),
    ])


def _rotation(lat_deg: float, lon_deg: float) -> np.ndarray:
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


def enu_to_geodetic(enu_m: np.ndarray, lat0_deg: float, lon0_deg: float,
                    alt0_m: float) -> tuple[float, float, float]:
    """ENU point (3,) in metres about the origin -> (lat_deg, lon_deg, alt_m), WGS-84."""
    ecef = _ecef(lat0_deg, lon0_deg, alt0_m) + _rotation(lat0_deg, lon0_deg).T @ np.asarray(
        enu_m, dtype=float)
    x, y, z = ecef
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1.0 - _E2))
    for _ in range(6):
        n = _A_M / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
        alt = p / np.cos(lat) - n
        lat = np.arctan2(z, p * (1.0 - _E2 * n / (n + alt)))
    n = _A_M / np.sqrt(1.0 - _E2 * np.sin(lat) ** 2)
    alt = p / np.cos(lat) - n
    return float(np.degrees(lat)), float(np.degrees(lon)), float(alt)


def geodetic_to_enu(lat_deg: float, lon_deg: float, alt_m: float, lat0_deg: float,
                    lon0_deg: float, alt0_m: float) -> np.ndarray:
    """(lat_deg, lon_deg, alt_m) -> ENU point (3,) in metres about the origin."""
    d = _ecef(lat_deg, lon_deg, alt_m) - _ecef(lat0_deg, lon0_deg, alt0_m)
    return _rotation(lat0_deg, lon0_deg) @ d

"""GNSS fixes (sensor_msgs/NavSatFix) as ENU positions with covariances around a datum, or refused with a reason.

- Geodesy: WGS84 geodetic -> local East North Up tangent plane at the datum (pymap3d.geodetic2enu, exact ECEF route,
  not a flat-earth approximation), in the world frame of the filter (ENU, like REP-105's map frame with x east).
- Covariance: NavSatFix.position_covariance is already ENU ("East, North, Up" in sensor_msgs/NavSatFix.msg), m^2, used
  as given for types 1-3 (approximated, diagonal known, known); type 0 (unknown) takes the fallback standard
  deviations (horizontal, vertical) of the parameters.
- Refused: a status below the minimum (sensor_msgs/NavSatStatus: -1 no fix, 0 fix, 1 SBAS, 2 GBAS = RTK here),
  non-finite latitude / longitude / altitude, latitudes outside [-90, 90], a non-finite or non-symmetric-PSD
  covariance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d

from prism_loc.messages import NavSatFix

STATUS_NAMES = {-1: "no fix", 0: "fix", 1: "SBAS fix", 2: "GBAS (RTK) fix"}
COVARIANCE_TYPE_UNKNOWN = 0


@dataclass(frozen=True)
class Datum:
    """The ENU origin: WGS84 latitude, longitude (deg) and ellipsoidal altitude (m)."""

    latitude: float
    longitude: float
    altitude: float

    def to_enu(self, latitude: float, longitude: float, altitude: float) -> np.ndarray:
        """(3,) m east, north, up of a geodetic point (deg, deg, m)."""
        e, n, u = pymap3d.geodetic2enu(latitude, longitude, altitude, self.latitude, self.longitude, self.altitude)
        return np.array([float(e), float(n), float(u)])

    def to_geodetic(self, enu: np.ndarray) -> tuple[float, float, float]:
        """(latitude deg, longitude deg, altitude m) of an ENU point (3,) m."""
        lat, lon, alt = pymap3d.enu2geodetic(
            *np.asarray(enu, dtype=float), self.latitude, self.longitude, self.altitude
        )
        return float(lat), float(lon), float(alt)


@dataclass(frozen=True)
class GnssPosition:
    """One usable fix: the antenna's ENU position and its covariance."""

    stamp: float  # s
    frame_id: str  # the antenna's frame (for its lever arm)
    position: np.ndarray  # (3,) m ENU around the datum
    covariance: np.ndarray  # (3, 3) m^2 ENU
    status: int
    covariance_from_message: bool  # False: the fallback standard deviations


@dataclass(frozen=True)
class GnssConversion:
    fix: GnssPosition | None  # None: refused
    refusal: str = ""  # why, naming the field and the value


def fallback_covariance(horizontal_std: float, vertical_std: float) -> np.ndarray:
    """(3, 3) m^2 diag(h^2, h^2, v^2) for fixes whose message says covariance type 0 (unknown)."""
    return np.diag([horizontal_std**2, horizontal_std**2, vertical_std**2])


def convert_fix(
    fix: NavSatFix,
    datum: Datum,
    min_status: int = 0,
    fallback_horizontal_std: float = 2.0,
    fallback_vertical_std: float = 4.0,
) -> GnssConversion:
    """The fix in ENU around `datum`, or a refusal saying which field is unusable."""
    where = f"NavSatFix at {fix.stamp:.3f} s"
    if fix.status < min_status:
        name = STATUS_NAMES.get(int(fix.status), "unknown status")
        wanted = STATUS_NAMES.get(int(min_status), str(min_status))
        return GnssConversion(None, f"{where}: status {fix.status} ({name}) below the minimum {min_status} ({wanted})")
    geodetic = np.array([fix.latitude, fix.longitude, fix.altitude], dtype=float)
    if not np.all(np.isfinite(geodetic)):
        return GnssConversion(
            None, f"{where}: latitude, longitude, altitude {geodetic.tolist()}: expected finite numbers"
        )
    if abs(geodetic[0]) > 90.0:
        return GnssConversion(None, f"{where}: latitude {geodetic[0]}: expected in [-90, 90] deg")
    if int(fix.position_covariance_type) == COVARIANCE_TYPE_UNKNOWN:
        covariance, from_message = fallback_covariance(fallback_horizontal_std, fallback_vertical_std), False
    else:
        covariance = np.asarray(fix.position_covariance, dtype=float).reshape(3, 3)
        from_message = True
        problem = _covariance_problem(covariance)
        if problem:
            return GnssConversion(None, f"{where}: position_covariance {covariance.ravel().tolist()}: {problem}")
    position = datum.to_enu(*geodetic)
    return GnssConversion(
        GnssPosition(float(fix.stamp), fix.frame_id, position, covariance, int(fix.status), from_message)
    )


def _covariance_problem(covariance: np.ndarray) -> str:
    if not np.all(np.isfinite(covariance)):
        return "expected finite values in m^2"
    # np.allclose(covariance, covariance.T, rtol=1e-9, atol=1e-12) on finite values, without its ~20 us of checks
    if not np.all(np.abs(covariance - covariance.T) <= 1e-12 + 1e-9 * np.abs(covariance.T)):
        return "expected a symmetric matrix"
    if np.linalg.eigvalsh(covariance).min() <= 0.0:
        return "expected a positive definite matrix (a zero variance would make the fix infinitely certain)"
    return ""


def datum_unset(latitude: float, longitude: float) -> bool:
    """The parameters' defaults, latitude and longitude 0: a point in the Gulf of Guinea that is no robot's map origin,
    so taken as "no datum given"."""
    return latitude == 0.0 and longitude == 0.0


def datum_distance_refusal(fix: GnssPosition, datum: Datum, max_distance: float, unset: bool) -> str:
    """Why `fix` is refused for its distance (m) from `datum` beyond `max_distance`, naming the parameters; "" when
    within. `unset`: the datum is the parameters' defaults (datum_unset)."""
    distance = float(np.linalg.norm(fix.position))
    if distance <= max_distance:
        return ""
    where = f"NavSatFix at {fix.stamp:.3f} s is {distance / 1000.0:,.1f} km from the datum"
    if unset:
        return (
            f"{where} (datum_latitude 0, datum_longitude 0: not set): GNSS refused; set datum_latitude, "
            "datum_longitude and datum_altitude to the map origin's WGS84 position"
        )
    return (
        f"{where} (datum_latitude {datum.latitude:g}, datum_longitude {datum.longitude:g}), beyond "
        f"gnss_max_datum_distance {max_distance:g} m: GNSS refused; is the datum the map's origin?"
    )

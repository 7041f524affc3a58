"""What fusion3d reports besides the pose: base_link's twist (nav_msgs/Odometry's, in base_link) with its covariance.

The filter's body is the IMU (eskf.py): velocity v in the world, orientation R = R(q) world <- imu, gyro bias b_w.
base_link sits at t_ib in the IMU frame with R_bi = base_link <- imu. With the body rate w = w_m - b_w (IMU frame):

    v_base (in base_link) = R_bi (R^T v + w x t_ib),      w_base = R_bi w

and, with the local orientation error (true R Exp(dtheta), Solà 2017 sec. 5) and R Exp(dtheta) ~ R (I + [dtheta]x)
(eq. 184 to first order): d(R^T v) = R^T dv + [R^T v]x dtheta, d(w x t_ib) = [t_ib]x db_w; the gyro's white noise n
(variance density^2 x rate per sample) enters w as -n. Covariance J P J^T + G Q G^T.
"""

from __future__ import annotations

import numpy as np

from prism_loc.fusion3d.eskf import DTH, DV, DWB, ERROR_DIM, Eskf
from prism_loc.fusion3d.so3 import rotation_matrix, skew


def base_twist(
    filt: Eskf, gyro: np.ndarray, mount: tuple[np.ndarray, np.ndarray], gyro_sample_var: float
) -> tuple[np.ndarray, np.ndarray]:
    """(twist (6,) vx vy vz wx wy wz in base_link m/s rad/s, covariance (6, 6)) at the filter's state.

    gyro (3,) rad/s: the latest raw gyro sample (IMU frame); mount (t_bi (3,), q_bi (4,)): the IMU in base_link;
    gyro_sample_var: (rad/s)^2 of one gyro sample's white noise."""
    twist, (r_bi, r, t_ib, v_body) = _twist(filt, gyro, mount)
    j = np.zeros((6, ERROR_DIM))
    j[0:3, DV] = r_bi @ r.T
    j[0:3, DTH] = r_bi @ skew(v_body)
    j[0:3, DWB] = r_bi @ skew(t_ib)
    j[3:6, DWB] = -r_bi
    g = np.vstack([r_bi @ skew(t_ib), -r_bi])  # (6, 3) of the gyro's white noise
    cov = j @ filt.P @ j.T + gyro_sample_var * (g @ g.T)
    return twist, 0.5 * (cov + cov.T)


def base_twist_only(filt: Eskf, gyro: np.ndarray, mount: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """`base_twist`'s twist (6,) alone, the same numbers without the covariance (the deskew of every scan)."""
    return _twist(filt, gyro, mount)[0]


def _twist(filt: Eskf, gyro: np.ndarray, mount: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, tuple]:
    t_bi, q_bi = mount
    r_bi = rotation_matrix(q_bi)
    t_ib = -r_bi.T @ np.asarray(t_bi, dtype=float)  # base_link's origin in the IMU frame
    r = rotation_matrix(filt.x.q)
    w = np.asarray(gyro, dtype=float) - filt.x.gyro_bias
    v_body = r.T @ filt.x.v
    twist = np.concatenate([r_bi @ (v_body + np.cross(w, t_ib)), r_bi @ w])
    return twist, (r_bi, r, t_ib, v_body)

"""fusion3d: an error-state Kalman filter over IMU, GNSS and (later) NDT registration (Solà 2017).

Pieces, one idea each: `so3` (Exp / Log / Jr), `eskf` (nominal state, propagation, update, reset), `gate`
(chi-square), `measurements` (GNSS lever arm, full pose), `gnss` (NavSatFix -> ENU), `initialization` (attitude,
gyro bias, position, yaw source), `params` (Fusion3dParams).
"""

from prism_loc.fusion3d.eskf import Eskf, ImuNoise, NominalState, UpdateOutcome
from prism_loc.fusion3d.gate import GateResult, gate
from prism_loc.fusion3d.params import Fusion3dParams

__all__ = ["Eskf", "Fusion3dParams", "GateResult", "ImuNoise", "NominalState", "UpdateOutcome", "gate"]

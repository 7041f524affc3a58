"""fusion3d: an error-state Kalman filter over IMU, GNSS and NDT registration (Solà 2017).

Pieces, one idea each: `so3` (Exp / Log / Jr), `eskf` (nominal state, propagation, update, reset), `gate`
(chi-square), `gated_update` (the gate with its lock-out guard), `measurements` (GNSS lever arm, full pose), `gnss`
(NavSatFix -> ENU), `initialization` (attitude, gyro bias, position, yaw source), `seeding` (the filter from an
initial state, a re-seed), `ndt_correction` (scan preparation and registration against the map), `frames` (mounts,
lever arms and the published pose from TF), `corrections` (the record of every correction for the studio's plots),
`status` (the diagnostics values and level), `output` (the twist), `params` (Fusion3dParams), `run` (the state a
snapshot copies, the pending IMU's batch), `start` (before the first state: initializer, yaw sweep, the start),
`correct` (the GNSS and NDT correction paths), `state_view` (the EstimatorState and drawables), `relocalize` (the
global search), and `localizer` (Fusion3dLocalizer: the estimator's flow over them).
"""

from prism_loc.fusion3d.eskf import Eskf, ImuNoise, NominalState, UpdateOutcome
from prism_loc.fusion3d.gate import GateResult, gate
from prism_loc.fusion3d.params import Fusion3dParams

__all__ = ["Eskf", "Fusion3dParams", "GateResult", "ImuNoise", "NominalState", "UpdateOutcome", "gate"]

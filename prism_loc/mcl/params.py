"""The MCL parameters every planar MCL backend shares, declared once: one function per field.

A backend's parameter dataclass keeps its own field order (the GUI and the YAML follow it) and calls these where
the field goes, e.g. `min_particles: int = mcl_params.min_particles(500)`. Where backends differ on purpose the
function takes the default (particle counts, the base frame) or the words that differ (what the odometry lags),
and the backend says why beside the call. Names, ranges, units and nav2 aliases are nav2_amcl's
(nav2_amcl/src/amcl_node.cpp, `add_parameter`; pf.c), so a user who tunes one backend finds the same knobs in
the other. The cross-field rule on these fields is `check_particle_counts`.
"""

from __future__ import annotations

import math
from typing import Protocol

from prism_loc import params as P
from prism_loc.errors import UserError

NAV2_ALPHA = 0.2  # nav2_amcl's default for alpha1 .. alpha5
ROBOT_MODELS = ("differential", "omnidirectional")
# nav2 names its motion models by plugin class (nav2_amcl/plugins.xml); both spellings load.
ROBOT_MODEL_ALIASES = {
    "nav2_amcl::DifferentialMotionModel": "differential",
    "nav2_amcl::OmniMotionModel": "omnidirectional",
    "omni": "omnidirectional",
}

# Variance factors, not standard deviations: nav2's DifferentialMotionModel draws the rotation noise with std
# sqrt(alpha1 * rot^2 + alpha2 * trans^2) (Thrun et al. table 5.6, with the squares as nav2 writes).
_ALPHA_DOCS = {
    "alpha1": "Variance factor of the rotation noise from rotation: rotation std = sqrt(alpha1 rot^2 + alpha2 trans^2)",
    "alpha2": "Variance factor of the rotation noise from translation (m^2 to rad^2 in the rotation std)",
    "alpha3": "Variance factor of the translation noise from translation: trans std = sqrt(alpha3 trans^2 + alpha4 rot^2)",
    "alpha4": "Variance factor of the translation noise from rotation (rad^2 to m^2 in the translation std)",
    "alpha5": "Omnidirectional model only: variance factor of the sideways (strafe) noise from translation",
}


class ParticleCounts(Protocol):
    min_particles: int
    max_particles: int


# --- motion (prism_loc.mcl.motion; Thrun et al. table 5.6)


def alpha(nav2: str, default: float, *, against_nav2: bool) -> float:
    """Motion noise `nav2` (alpha1 .. alpha5). `against_nav2`: a backend that loads nav2 files names nav2's value
    in the doc and records it as `nav2_default` where its own default differs."""
    doc = f"{_ALPHA_DOCS[nav2]}; also known as {nav2}"
    if not against_nav2:
        return P.param(default, doc=doc, group="motion", low=0.0, high=10.0, step=0.01, nav2=nav2)
    return P.param(
        default,
        doc=f"{doc} (nav2: {NAV2_ALPHA})",
        group="motion",
        low=0.0,
        high=10.0,
        step=0.01,
        nav2=nav2,
        nav2_default=NAV2_ALPHA if default != NAV2_ALPHA else None,
    )


def robot_model_type() -> str:
    return P.param(
        "differential",
        doc="Odometry motion model: differential drive or omnidirectional (nav2 plugin names accepted)",
        group="motion",
        nav2="robot_model_type",
        choices=ROBOT_MODELS,
        choice_aliases=ROBOT_MODEL_ALIASES,
    )


# --- particles (nav2_amcl/src/pf/pf.c)


def min_particles(default: int) -> int:
    return P.param(
        default,
        doc="Fewest particles KLD sampling keeps",
        group="particles",
        low=1,
        high=1_000_000,
        step=1,
        nav2="min_particles",
    )


def max_particles(default: int) -> int:
    return P.param(
        default,
        doc="Most particles; also the count drawn at an initial pose",
        group="particles",
        low=1,
        high=1_000_000,
        step=1,
        nav2="max_particles",
    )


def pf_err() -> float:
    return P.param(
        0.05,
        doc="KLD sampling: bound on the KL divergence between sample and true posterior (Fox 2003, epsilon)",
        group="particles",
        low=0.001,
        high=1.0,
        step=0.001,
        nav2="pf_err",
    )


def pf_z() -> float:
    return P.param(
        0.99,
        doc="KLD sampling: the standard normal quantile z_(1-delta) of Fox 2003; nav2 passes this value as z itself",
        group="particles",
        low=0.01,
        high=10.0,
        step=0.01,
        nav2="pf_z",
    )


# --- update (prism_loc.mcl.policies)


NAV2_UPDATE_MIN_D = 0.25  # m, nav2_amcl's default
NAV2_UPDATE_MIN_A = 0.2  # rad, nav2_amcl's default


def update_min_d(default: float = NAV2_UPDATE_MIN_D) -> float:
    """`default`: a backend that departs from nav2's 0.25 m records it as `nav2_default` and says why."""
    return P.param(
        default,
        doc=f"Odometry translation (along odom x or y) needed before a filter update (nav2: {NAV2_UPDATE_MIN_D})",
        group="update",
        unit="m",
        low=0.0,
        high=10.0,
        step=0.01,
        nav2="update_min_d",
        nav2_default=NAV2_UPDATE_MIN_D if default != NAV2_UPDATE_MIN_D else None,
    )


def update_min_a(default: float = NAV2_UPDATE_MIN_A) -> float:
    """`default`: as update_min_d's."""
    return P.param(
        default,
        doc=f"Odometry rotation needed before a filter update (nav2: {NAV2_UPDATE_MIN_A})",
        group="update",
        unit="rad",
        low=0.0,
        high=math.pi,
        step=0.01,
        nav2="update_min_a",
        nav2_default=NAV2_UPDATE_MIN_A if default != NAV2_UPDATE_MIN_A else None,
    )


def resample_interval() -> int:
    return P.param(
        1, doc="Filter updates between resamplings", group="update", low=1, high=100, step=1, nav2="resample_interval"
    )


# --- recovery (augmented MCL, Thrun et al. table 8.3; prism_loc.mcl.recovery)


def recovery_alpha_slow() -> float:
    return P.param(
        0.0,
        doc="Decay rate of the slow average likelihood (0 disables recovery; nav2 suggests 0.001)",
        group="recovery",
        low=0.0,
        high=1.0,
        step=0.001,
        nav2="recovery_alpha_slow",
    )


def recovery_alpha_fast() -> float:
    return P.param(
        0.0,
        doc="Decay rate of the fast average likelihood (0 disables recovery; nav2 suggests 0.1)",
        group="recovery",
        low=0.0,
        high=1.0,
        step=0.001,
        nav2="recovery_alpha_fast",
    )


# --- frames


def base_frame_id(default: str) -> str:
    return P.param(default, doc="Robot base frame", group="frames", nav2="base_frame_id")


def odom_frame_id() -> str:
    return P.param("odom", doc="Odometry frame", group="frames", nav2="odom_frame_id")


def global_frame_id() -> str:
    return P.param("map", doc="Map frame the estimate is given in", group="frames", nav2="global_frame_id")


def transform_tolerance(measurement: str) -> float:
    """`measurement`: what the backend's odometry lags, as the doc says it ("a scan", "a cloud")."""
    return P.param(
        1.0,
        doc=f"How far past the newest TF sample a lookup may clamp (odometry lagging {measurement})",
        group="frames",
        unit="s",
        low=0.0,
        high=10.0,
        step=0.05,
        nav2="transform_tolerance",
    )


# --- initial pose


def set_initial_pose() -> bool:
    return P.param(
        False,
        doc="Start from initial_pose_* instead of waiting for an initial pose",
        group="initial_pose",
        nav2="set_initial_pose",
    )


def _initial_coordinate(axis: str, doc: str, unit: str = "m") -> float:
    return P.param(
        0.0, doc=doc, group="initial_pose", unit=unit, low=-1e6, high=1e6, step=0.01, nav2=f"initial_pose.{axis}"
    )


def initial_pose_x() -> float:
    return _initial_coordinate("x", "Initial x in the map")


def initial_pose_y() -> float:
    return _initial_coordinate("y", "Initial y in the map")


def initial_pose_z(doc: str) -> float:
    """`doc` says what the backend does with z (planar particles use none)."""
    return _initial_coordinate("z", doc)


def initial_pose_yaw() -> float:
    return P.param(
        0.0,
        doc="Initial yaw in the map",
        group="initial_pose",
        unit="rad",
        low=-2 * math.pi,
        high=2 * math.pi,
        step=0.01,
        nav2="initial_pose.yaw",
    )


# The spread nav2 starts from without a known pose (amcl_node.cpp, initOdometry: init_cov_ = 0.5^2, 0.5^2,
# (pi/12)^2), the same as RViz's "2D Pose Estimate"; nav2 has no parameter for it.
def initial_std_x() -> float:
    return P.param(
        0.5,
        doc="Std of x of the initial particle cloud",
        group="initial_pose",
        unit="m",
        low=0.0,
        high=100.0,
        step=0.01,
    )


def initial_std_y() -> float:
    return P.param(
        0.5,
        doc="Std of y of the initial particle cloud",
        group="initial_pose",
        unit="m",
        low=0.0,
        high=100.0,
        step=0.01,
    )


def initial_std_yaw() -> float:
    return P.param(
        math.pi / 12,
        doc="Std of yaw of the initial particle cloud",
        group="initial_pose",
        unit="rad",
        low=0.0,
        high=2 * math.pi,
        step=0.01,
    )


def check_particle_counts(params: ParticleCounts) -> None:
    """The cross-field rule on the particle counts, for a backend's __post_init__."""
    if params.min_particles > params.max_particles:
        raise UserError(
            f"min_particles ({params.min_particles}) must not exceed max_particles ({params.max_particles})"
        )

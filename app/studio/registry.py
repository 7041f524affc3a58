"""What the studio shows, in order: scene layers and GUI panels.

Adding a view is one class and one line here, as `CandidateLayer` (drawing `state.candidates` and
`candidate_posteriors`) and `GlobalLocalizationPanel` (a button posting `Session.start_global_localization`
to the replay thread) were added.
"""

from __future__ import annotations

from app.studio.ab_panel import ABPanel
from app.studio.cloud_layers import (
    EllipsoidLayer,
    EstimatePath3dLayer,
    MapCloudLayer,
    MarkerLayer,
    PoseAxesLayer,
    PoseCovarianceLayer,
    RawCloudLayer,
    ScoredCloudLayer,
)
from app.studio.diagnostics_panel import DiagnosticsPanel
from app.studio.layer_menu import LegendPanel
from app.studio.layers import LikelihoodFieldLayer, MapLayer, MetricGridLayer
from app.studio.live_panel import LivePanel
from app.studio.record_panel import RecordPanel
from app.studio.replay_panel import ReplayPanel
from app.studio.robot_layers import (
    EstimateLayer,
    GhostEstimateLayer,
    GhostParticleLayer,
    GhostTrajectoryLayer,
    ParticleLayer,
    ScanLayer,
    TrajectoryLayer,
)
from app.studio.seed_layers import (
    Candidate3dLayer,
    CandidateLayer,
    CandidateScanLayer,
    ProjectionLayer,
    SeedLayer,
)
from app.studio.seed_tool import GlobalLocalizationPanel, InitialPosePanel
from app.studio.source_panel import ErrorBanner, SourcePanel
from app.studio.tuning_panel import TuningPanel
from app.studio.view_panel import ViewPanel

# Drawn in this order every frame (static layers skip work when their input did not change).
LAYERS = (
    MapLayer,
    MapCloudLayer,
    MetricGridLayer,
    LikelihoodFieldLayer,
    ProjectionLayer,  # a 3D global search's structure cells, on the ground: under everything drawn on it
    EllipsoidLayer,
    TrajectoryLayer,
    GhostTrajectoryLayer,  # A/B: B's ghost, drawn from frame.b; nothing without a B
    EstimatePath3dLayer,
    ParticleLayer,
    GhostParticleLayer,
    ScanLayer,
    RawCloudLayer,
    ScoredCloudLayer,
    MarkerLayer,
    EstimateLayer,
    GhostEstimateLayer,
    PoseAxesLayer,
    PoseCovarianceLayer,
    SeedLayer,
    CandidateLayer,
    Candidate3dLayer,
    CandidateScanLayer,
)

# Folders in the side panel, top to bottom (the Layers folder, built from LAYERS, comes last).
PANELS = (
    ErrorBanner,
    LegendPanel,  # open, above everything else: what the colours of the layers on screen mean
    ReplayPanel,
    LivePanel,  # in place of Replay on a live source (`--connect`)
    InitialPosePanel,
    GlobalLocalizationPanel,
    DiagnosticsPanel,
    TuningPanel,
    ABPanel,
    SourcePanel,
    ViewPanel,
    RecordPanel,
)

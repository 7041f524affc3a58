"""What the studio shows, in order: scene layers and GUI panels.

Adding a view is one class and one line here: e.g. a global-localization candidate layer
(`CandidateLayer(Layer)` drawing `state.candidates` / `candidate_posteriors`) goes in LAYERS, and its
"Global localization" button panel (`Panel` subclass posting an action to `studio.controller`) in PANELS.
"""

from __future__ import annotations

from app.studio.diagnostics_panel import DiagnosticsPanel
from app.studio.layers import LikelihoodFieldLayer, MapLayer, MetricGridLayer
from app.studio.replay_panel import ReplayPanel
from app.studio.robot_layers import EstimateLayer, ParticleLayer, ScanLayer, SeedLayer, TrajectoryLayer
from app.studio.seed_tool import InitialPosePanel
from app.studio.source_panel import ErrorBanner, SourcePanel
from app.studio.tuning_panel import TuningPanel

# Drawn in this order every frame (static layers skip work when their input did not change).
LAYERS = (
    MapLayer,
    MetricGridLayer,
    LikelihoodFieldLayer,
    TrajectoryLayer,
    ParticleLayer,
    ScanLayer,
    EstimateLayer,
    SeedLayer,
)

# Folders in the side panel, top to bottom (the Layers folder, built from LAYERS, comes last).
PANELS = (
    ErrorBanner,
    ReplayPanel,
    InitialPosePanel,
    DiagnosticsPanel,
    TuningPanel,
    SourcePanel,
)

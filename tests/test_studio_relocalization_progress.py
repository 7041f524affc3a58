"""The Global localization panel's progress (issue 21): the stage in words, the status, the scans used and the
candidates, from a real 3D search's state as it goes searching -> pending -> verifying k/n -> committed.

The search runs on tests/room3d.py's hand-built 10 m x 8 m room (a pillar at (7, 2) breaks its symmetry),
the sensor on the floor at (3 + 0.5 k, 4) m, its odometry exact: ~0.5 s for the search, milliseconds per scan after.
"""

from __future__ import annotations

import numpy as np
from room3d import room as _room

from app.studio.seed_tool import progress_markdown, relocalization_stage
from prism_loc.backend import EstimatorState
from prism_loc.global3d.global_localizer import GlobalLocalizer3d
from prism_loc.global3d.params import Relocalization3dParams
from prism_loc.ndt import NdtVoxelMap
from prism_loc.ndt3d.ground import GroundGrid


def test_the_panel_follows_a_3d_search_from_searching_to_committed_with_its_scans_and_candidates():
    room = _room(np.random.default_rng(3))
    params = Relocalization3dParams()
    assert (params.bbs_verify_scans, params.bbs_verify_min_translation) == (4, 0.5)  # the stages below count on it
    localizer = GlobalLocalizer3d(params, room, GroundGrid.build(room, 0.5), NdtVoxelMap.build(room, 1.0))
    localizer.start(0.0)
    rng = np.random.default_rng(0)
    shown = []
    for k in range(6):
        x = 3.0 + 0.5 * k  # 0.5 m per scan: each passes the motion gate
        odom = np.eye(4)
        odom[0, 3] = x - 3.0
        scan = room[rng.choice(len(room), 4000, replace=False)] - [x, 4.0, 0.0]
        state = EstimatorState()
        if k == 0:
            localizer.fill_state(state)
            shown.append(progress_markdown(state))
        localizer.add_scan(0.1 * (k + 1), scan, np.zeros(3), odom, rng)
        state = EstimatorState()
        localizer.fill_state(state)
        shown.append(progress_markdown(state))
    stages = [text.split("\n\n")[0] for text in shown]
    assert stages == [
        "searching the whole map at the next scan",
        "candidates found: move, the next scans tell them apart",
        *(f"verifying the candidates: {k} of 4 moving scans counted" for k in (1, 2, 3)),
        "committed: the best candidate is the pose",
        "committed: the best candidate is the pose",  # decided: the next scan is skipped, not counted
    ]
    assert "**relocalization** searching · **scans used / skipped** 0 / 0" in shown[0]
    assert "**relocalization** verifying 2/4" in shown[3] and "**scans used / skipped** 3 / 0" in shown[3]
    # the search scan and the four counted ones; the sixth skipped as decided
    assert "**scans used / skipped** 5 / 0" in shown[5] and "**scans used / skipped** 5 / 1" in shown[6]
    posterior = float(state.candidate_posteriors.max())
    assert posterior >= params.bbs_commit_posterior
    assert f"**candidates** {len(state.candidates)}, best p {posterior:.2f}" in shown[6]


def test_stages_in_words_for_every_status_a_backend_reports():
    assert relocalization_stage(None) == "" and relocalization_stage("") == ""
    assert relocalization_stage("verifying 7/30") == "verifying the candidates: 7 of 30 moving scans counted"
    assert relocalization_stage("ambiguous").startswith("ambiguous: no candidate dominates")
    assert progress_markdown(EstimatorState()) == ""  # idle: no text under the button
    ambiguous = EstimatorState(
        relocalization="ambiguous",
        candidates=np.zeros((2, 3)),
        candidate_posteriors=np.array([0.55, 0.45]),
        diagnostics={"reloc_scans_used": 31.0, "reloc_scans_skipped": 2.0},
    )
    assert progress_markdown(ambiguous).endswith("**scans used / skipped** 31 / 2 · **candidates** 2, best p 0.55")
    scores_only = EstimatorState(relocalization="pending: waiting for motion", candidates=np.zeros((3, 3)))
    assert progress_markdown(scores_only).endswith("**candidates** 3")  # no posteriors yet: the count alone

"""Global relocalization: exact branch-and-bound scan matching and multi-scan verification of its candidates.

`GlobalLocalizer` is the whole thing behind one small API; `BranchAndBoundMatcher` and `HypothesisVerifier`
are its two halves, usable alone (e.g. a windowed re-match around a pose).
"""

from prism_loc.relocalization.bbs import BranchAndBoundMatcher, MatchResult
from prism_loc.relocalization.global_localizer import GlobalLocalizer
from prism_loc.relocalization.params import RelocalizationParams
from prism_loc.relocalization.verify import HypothesisVerifier

__all__ = ["BranchAndBoundMatcher", "GlobalLocalizer", "HypothesisVerifier", "MatchResult", "RelocalizationParams"]

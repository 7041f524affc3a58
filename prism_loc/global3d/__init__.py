"""3D global localization on a .pcd map: a scan levelled on its floor, projected, branch-and-bound searched over the
map's projection (laser2d's search tree on a derived grid), refined by 6-DoF NDT, then verified over moving scans.

Modules: levelling (gravity from the scan's floor), projection (the map's and the scan's structure in a height
band above the ground), search (one scan -> ranked candidates), global_localizer (the verification's state
machine), params (its tuning surface, shared by the 3D backends).
"""

from prism_loc.global3d.global_localizer import GlobalLocalizer3d
from prism_loc.global3d.params import Relocalization3dParams
from prism_loc.global3d.search import Candidates3d, GlobalSearch3d

__all__ = ["Candidates3d", "GlobalLocalizer3d", "GlobalSearch3d", "Relocalization3dParams"]

"""prism_loc: LiDAR localization cores (numpy + scipy), with no dependency on the web layer."""

import os

# The numba kernels' prange threads run on OpenMP, whose idle threads spin by default: on a machine busier than
# its cores (shared, or `tune --workers N`) a spinning thread holds the core its partner waits for, and laser2d's
# sensor kernel (2000 particles x 240 beams) cost 8.2 ms CPU / 16 ms wall a call against 1.6 / 3.2 ms with one
# thread; with passive waiting 1.6 ms CPU on two threads (issue 22, load ~12 on 2 cores). Results do not depend on
# it (each kernel's sums are per particle, in a fixed order). Set before the OpenMP runtime loads, at the first
# parallel call; a value the user set is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "passive")

__version__ = "0.1.0"

"""prism_loc: LiDAR localization cores (numpy + scipy), with no dependency on the web layer."""

__version__ = "0.1.0"

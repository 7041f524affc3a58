"""The viser studio (`python launch.py`): one page over one Session.

- `server.serve(args)`: start viser on the host/port asked, print the URL, open the map and log.
- `studio.Studio`: wires the replay thread (`replay.ReplayController`, the only user of the Session), the
  renderer (`render.FrameRenderer`, newest frame only) and the registries of `registry.py`.
- Layers (`layers.py`, `robot_layers.py`) draw a `frame.Frame` into the scene; panels (`*_panel.py`,
  `seed_tool.py`) build one GUI folder each; `drawing.py` is their pure-numpy geometry.
"""

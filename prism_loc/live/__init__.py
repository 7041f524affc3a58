"""Live: the estimator on a running robot through foxglove_bridge (the Foxglove WebSocket protocol), no ROS here.

`protocol` (frames), `client` (the socket's thread, reconnects), `stream` (bounded queue, newest kept), `reader`
(the stream as a LogReader: the log path's decoders), `session` (`open_live`, `LiveSession`, `run_live`),
`recorder` (`--record-to`), `publish` (/initialpose, `--publish`). No viser: the studio's live panel is in app/.
"""

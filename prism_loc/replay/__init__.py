"""The replay: one backend driven over one log with the user's actions on the same timeline.

`session` (clock, events, snapshots, seek), `inputs` (which topic feeds which role: `wire_inputs`),
`topics` (topic discovery by type), `record` (the histories a seek truncates), `snapshots`,
`timeline` (events and their order), `session_histories` (the session's read-only histories),
`session_diagnostics` (its status and diagnostics), `open_session` (the one way `evaluate`
and the studio open a replay) and `params_files` (a backend's parameters from ours or nav2's YAML).
"""

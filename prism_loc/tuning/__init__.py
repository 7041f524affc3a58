"""Automatic tuning of a backend's parameters against a reference (`tune`): the search space from the parameter
spec (`space`), the objective over logs and seeds (`objective`, `runs`) and the offline report (`report`).
Optuna itself is used only by `app/commands/tune.py`; these modules import numpy and prism_loc alone."""

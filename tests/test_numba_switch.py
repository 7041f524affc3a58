"""NumbaSwitch: the kernels when on and importable, the numpy reference (None) when switched off or missing."""

from __future__ import annotations

from prism_loc.numba_switch import NumbaSwitch


def test_use_returns_the_previous_setting_and_off_means_the_reference():
    switch = NumbaSwitch("json")  # any importable module stands for a kernel module
    assert switch.kernels().__name__ == "json"
    assert switch.use(False) is True and switch.kernels() is None
    assert switch.use(True) is False and switch.kernels().__name__ == "json"


def test_a_module_that_does_not_import_gives_the_reference():
    assert NumbaSwitch("prism_loc.no_such_kernels").kernels() is None

"""The command line's shared argument parsers (app/arg_types.py)."""

from __future__ import annotations

import pytest

from app import arg_types
from prism_loc.errors import UserError


def test_number_pair_reads_two_numbers_and_none_when_not_given():
    assert arg_types.number_pair("20:5.5", "--scan-gap", "START:LEN in seconds", "20:5") == (20.0, 5.5)
    assert arg_types.number_pair("-1e1:2", "--gnss-jump", "T:METRES (s, m)", "30:2") == (-10.0, 2.0)
    assert arg_types.number_pair(None, "--scan-gap", "START:LEN in seconds", "20:5") is None


@pytest.mark.parametrize("text", ["20", "", "a:5", "5:", "nan:5", "5:inf", "1:2:3"])
def test_number_pair_names_the_option_its_shape_and_an_example(text):
    with pytest.raises(UserError) as caught:
        arg_types.number_pair(text, "--gnss-outage", "START:LEN in seconds", "20:5")
    assert str(caught.value) == f"--gnss-outage {text!r}: expected START:LEN in seconds, e.g. 20:5"

"""The unknown-unit error lists exactly the spellings that are accepted (issue 20: it listed five
of the thirty, leaving out e.g. ``meter second-1``)."""

from __future__ import annotations

import re

import pytest
from nc_factory import write_grid

from ocean_current_core.readers import ReaderOptions
from ocean_current_core.errors import InputFileError
from ocean_current_core.readers import open_current_file, velocity_factor
from ocean_current_core.readers.base import VELOCITY_UNITS


def listed(message: str) -> dict[str, float]:
    """The spellings a message lists, each with the factor it says."""
    body = re.search(r"known, case and spacing aside: (.*); or give --units\)$", message)
    assert body, message
    out = {}
    for group in body.group(1).split("; "):
        names, factor = re.fullmatch(r"(.*) \(x (\S+) to m/s\)", group).groups()
        out.update({n: float(factor) for n in names.split(", ")})
    return out


def test_the_message_lists_every_accepted_spelling_and_only_those():
    with pytest.raises(InputFileError, match=r"^f\.nc: unknown velocity unit 'knots'") as exc:
        velocity_factor("knots", "f.nc")
    names = listed(str(exc.value))
    assert names == VELOCITY_UNITS
    assert "meter second-1" in names
    for name, factor in names.items():  # each listed spelling is taken, case and spacing aside
        assert velocity_factor(name, "f.nc") == factor
        assert velocity_factor(f"  {name.upper()} ".replace(" ", "  "), "f.nc") == factor


def test_a_file_with_an_unknown_unit_gets_the_full_list(tmp_path):
    path = write_grid(tmp_path / "unit.nc", units="furlong/fortnight", times=(100.0,))
    with pytest.raises(InputFileError) as exc:
        open_current_file(str(path))
    assert "unit.nc: variable 'u': unknown velocity unit 'furlong/fortnight'" in str(exc.value)
    assert listed(str(exc.value)) == VELOCITY_UNITS
    with open_current_file(str(path), options=ReaderOptions(units="meter second-1")) as f:
        assert f.u_units == "meter second-1"

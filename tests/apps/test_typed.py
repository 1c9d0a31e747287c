"""What typing the applications found (issue 22 part 5): the listing commands on a published
Zarr store, which has no catalog of months (``months``/``info`` died with an AttributeError
traceback), are refused in one line; the project's own stores are listed as before."""

from __future__ import annotations

import json
import re

import pytest

from cli_helpers import one_line, run_cli
from ocean_current_core.apps.cli import main
from test_arco import write_arco

REFUSED = (r"^ocean-current: error: --db .*published\.zarr: a published Zarr store; {} lists "
           r"the project's stores only \(an SQLite database or its Zarr archive\)")


@pytest.fixture
def published(tmp_path) -> str:
    return write_arco(tmp_path / "published.zarr", "geoChunked")


def test_months_of_a_published_zarr_store_is_refused_in_one_line(published):
    """As a user runs it: exit 2, one line, no traceback."""
    proc = run_cli("months", "--db", published)
    one_line(proc, REFUSED.format("months"))
    assert proc.stdout == ""


@pytest.mark.parametrize("several", [False, True], ids=["one store", "with another"])
@pytest.mark.parametrize("command", ["months", "info"])
def test_listing_a_published_zarr_store_is_refused(published, default_db_path, capsys,
                                                    command, several):
    dbs = ["--db", default_db_path, "--db", published] if several else ["--db", published]
    assert main([command, *dbs]) == 2
    err = capsys.readouterr().err.strip()
    assert re.search(REFUSED.format(command), err) and "\n" not in err, err


def test_the_projects_stores_are_still_listed(default_db_path, capsys):
    assert main(["months", "--db", default_db_path, "--json"]) == 0
    months = json.loads(capsys.readouterr().out)
    assert [m["time"][:7] for m in months] == ["2020-01", "2020-02", "2020-03"]
    assert main(["info", "--db", default_db_path, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["snapshots"] == 3


def test_query_points_given_as_offsets_keep_them(default_db_path, tmp_path, capsys):
    """``--points`` of east,north,depth (metres from --origin-lat/--origin-lon): each record
    keeps its offsets beside the position they give."""
    from ocean_current_core.geodesy import offset_to_geographic

    points = tmp_path / "offsets.csv"
    points.write_text("east,north,depth\n1000,-500,20\n")
    assert main(["query", "--db", default_db_path, "--points", str(points), "--origin-lat", "30",
                 "--origin-lon", "131", "--json"]) == 0
    [rec] = json.loads(capsys.readouterr().out)
    lat, lon = offset_to_geographic(30.0, 131.0, 1000.0, -500.0)
    assert (rec["east"], rec["north"]) == (1000.0, -500.0) and rec["valid"]
    assert rec["lat"] == pytest.approx(lat) and rec["lon"] == pytest.approx(lon)

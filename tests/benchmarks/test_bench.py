"""The benchmark's baselines are what they claim to be (issue 10): the paper's way gives the
spline method's answers, and every side of a comparison is measured by the same protocol."""

from __future__ import annotations

import numpy as np
import pytest

from ocean_current_core import CurrentDatabase, current_field
from ocean_current_core.apps.bench import measure, ocean_points, paper_query, run


def test_the_papers_way_gives_the_spline_answer(default_db_path):
    with CurrentDatabase(default_db_path) as db:
        field = current_field(db, None)
        lat, lon, z = ocean_points(field, 300)
        sid = db.snapshot_id(field.time)
        diffs = []
        for k in range(300):
            pu, pv = paper_query(db.connection, sid, lat[k], lon[k], z[k])
            u, v = field.velocity(lat[k], lon[k], z[k], "spline")
            diffs.append(max(abs(pu - u), abs(pv - v)))
    d = np.array(diffs)
    answered = np.isfinite(d)
    # Where its range retrieval finds the corner columns, the paper's SQL + fit per query is
    # the precomputed spline to rounding (6e-17 measured); it finds them at >= 296 of 300.
    assert answered.sum() >= 296
    assert d[answered].max() < 1e-15


@pytest.mark.slow
def test_one_protocol_for_every_side(default_db_path):
    calls = []
    m = measure(lambda: calls.append(1), 7)
    assert len(calls) == 8 and m["repeats"] == 7  # one warm-up, then the timed calls
    with CurrentDatabase(default_db_path) as db:
        r = run(db, None, n_points=2000, single_points=50, batch_repeats=2)
    p = r["protocol"]
    assert (p["single_points"], p["batch_points"], p["batch_repeats"]) == (50, 2000, 2)
    lin, cub = r["scipy_rgi"]["linear"], r["scipy_rgi"]["cubic"]
    assert lin["points"] == cub["points"] == 2000  # the same points on every side
    assert lin["like_for_like"] and lin["compared_with"] == "trilinear"
    assert not cub["like_for_like"] and cub["compared_with"] == "spline"
    assert all("(same method)" in k or "different methods" in k or "paper" in k
               for k in r["ratios"])
    assert r["paper_baseline"]["queries"] == 50

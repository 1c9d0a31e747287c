"""Fuzzed NetCDF files into a database (issue 14): hypothesis builds valid and mutated files,
each ingested into a copy of a database in a worker subprocess with a timeout (see
``fuzz_netcdf``). ``make test`` runs a slice (``OCEAN_CURRENT_FUZZ_CASES``, 150 by default);
``make fuzz`` runs 10 000 and prints the counts and the distinct refusals. Deterministic from
``OCEAN_CURRENT_FUZZ_SEED``. Reproducers of failing cases are kept in ``fuzz-failures/`` of
``OCEAN_CURRENT_RELIABILITY_OUT`` (``make fuzz``: ``out/reliability/``; else a temporary one)."""

from __future__ import annotations

import json
import math
import os

import pytest
from fuzz_netcdf import (CALENDARS, TIME_UNITS, VEL_UNITS, Campaign)
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

from ocean_current_core import CurrentDatabase

pytestmark = pytest.mark.slow  # every test here starts processes

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CASES = int(os.environ.get("OCEAN_CURRENT_FUZZ_CASES", "150"))
SEED = int(os.environ.get("OCEAN_CURRENT_FUZZ_SEED", "20261213"))
OUT = os.environ["OCEAN_CURRENT_RELIABILITY_OUT"]  # conftest: a temporary one unless named

SPECIALS = [math.nan, math.inf, -math.inf, 1e30, 1e300, -0.0, 5e-324, 99.0, 101.0]
ATTRS = ["lon.units", "lat.units", "depth.units", "time.units", "u.units", "v.units",
         "lon.standard_name", "lat.standard_name", "u.standard_name", "v.standard_name",
         "depth.positive", "time.standard_name"]
DIMS = ["time", "depth", "lat", "lon"]

# Each field: (a valid value's strategy, a mutated value's strategy). A case is a valid file
# with 0 (two cases in five), 1, 2 or 3 fields mutated.
FIELDS = {
    "shape": (st.tuples(st.integers(1, 3), st.integers(1, 4), st.integers(1, 4),
                        st.integers(1, 5)),
              st.tuples(st.integers(0, 3), st.integers(0, 4), st.integers(0, 4),
                        st.integers(0, 5)).filter(lambda t: 0 in t)),
    "lon0": (st.sampled_from([-20.5, 0.0, 100.0, 179.5, 350.0]),
             st.sampled_from([-180.0, 400.0, -720.0])),
    "dlon": (st.sampled_from([0.25, 1.0, 7.5]), st.sampled_from([90.0, 200.0, 1e-9])),
    "lat0": (st.sampled_from([-80.0, -10.0, 40.0]), st.sampled_from([-95.0, 85.0])),
    "dlat": (st.sampled_from([0.25, 1.0, 5.0]), st.just(30.0)),
    "t0": (st.sampled_from([0.0, 15.5, 100.0]),
           st.sampled_from([1e6, -5.0, 730120.0, 1e300, -1e15])),
    "dt": (st.sampled_from([1.0, 0.5, 30.0]), st.sampled_from([0.0, -1.0, 1e-12])),
    "order": (st.just(DIMS), st.permutations(DIMS)),
    "time_units": (st.sampled_from(TIME_UNITS[:3]), st.sampled_from(TIME_UNITS[3:])),
    "calendar": (st.sampled_from(["standard", "gregorian", None]),
                 st.sampled_from(CALENDARS)),
    "vel_units": (st.sampled_from(VEL_UNITS[:5]), st.sampled_from(VEL_UNITS[5:])),
    "dtype": (st.sampled_from(["f4", "f8"]), st.just("i2")),
    "fill": (st.none(), st.sampled_from([-999.0, 1e20])),
    "unlimited": (st.just(False), st.just(True)),
    "specials": (st.just([]), st.lists(st.fixed_dictionaries({
        "component": st.sampled_from(["u", "v"]), "value": st.sampled_from(SPECIALS)}),
        min_size=1, max_size=3)),
    "axis_mutations": (st.just({}), st.dictionaries(
        st.sampled_from(DIMS), st.sampled_from(["descending", "duplicate", "nan"]),
        min_size=1, max_size=2)),
    "drop_attrs": (st.just([]), st.lists(st.sampled_from(ATTRS), min_size=1, max_size=2,
                                         unique=True)),
    "flips": (st.just([]), st.lists(st.floats(0, 1), min_size=1, max_size=3)),
    "truncate": (st.none(), st.floats(0.05, 0.999)),
}


@st.composite
def cases(draw):
    n = draw(st.sampled_from([0, 0, 1, 1, 2, 3]))
    mutated = set(draw(st.lists(st.sampled_from(sorted(FIELDS)), min_size=n, max_size=n,
                                unique=True)))
    case = {"seed": draw(st.integers(0, 2 ** 31))}
    for name, (valid, odd) in FIELDS.items():
        case[name] = draw(odd if name in mutated else valid)
    case["mutated"] = sorted(mutated)
    return case


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    template = str(d / "template.db")
    # An empty database (its schema, no snapshot): a store holds one grid, so a template that
    # held a snapshot would refuse every fuzzed grid but its own, and the campaign would test
    # that refusal alone. Refusals on a store that holds data: test_store_safety, test_faults.
    with CurrentDatabase(template, create=True):
        pass
    c = Campaign(template, str(d / "work"), os.path.join(OUT, "fuzz-failures"))
    yield c
    c.close()


def test_fuzzed_netcdf_is_ingested_exactly_or_refused_cleanly(campaign):
    for cal in ("noleap", "360_day"):  # two hand-made cases first: a valid file and a crash
        campaign.run({"seed": 1, "shape": [2, 2, 3, 4], "lon0": 10.0, "dlon": 1.0,
                      "lat0": 40.0, "dlat": 1.0, "t0": 3.0, "dt": 1.0, "order": DIMS,
                      "time_units": "days since 2000-01-01", "calendar": cal,
                      "vel_units": "cm/s", "dtype": "f4", "fill": None, "unlimited": False})

    @settings(max_examples=CASES, deadline=None, database=None,
              suppress_health_check=list(HealthCheck),
              phases=[Phase.explicit, Phase.generate, Phase.shrink])
    @seed(SEED)
    @given(case=cases())
    def one(case):
        res = campaign.run(case)
        assert res["result"] != "fail", res

    try:
        one()
    finally:
        summary = campaign.summary()
        os.makedirs(OUT, exist_ok=True)
        with open(os.path.join(OUT, "fuzz_netcdf.json"), "w") as fh:
            json.dump(summary, fh, indent=1)
        print(f"\nfuzz netcdf: {summary['cases']} cases in {summary['seconds']:.0f} s: "
              f"{summary['counts']}; {summary['distinct_messages']} distinct refusals")
    assert summary["counts"].get("ok", 0) >= max(CASES // 20, 2), summary["counts"]
    assert summary["counts"].get("refused", 0) >= CASES // 4, summary["counts"]

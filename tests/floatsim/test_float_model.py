"""The profiling float against its analytic cases."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from nc_factory import write_grid

from ocean_current_core import CurrentDatabase
from ocean_current_core.errors import ConfigError
from ocean_current_core.field import TimeVaryingCurrent
from ocean_current_core.floatsim import (FloatParameters, Phase, load_parameters,
                                            neutral_depth, rk4_vertical, simulate,
                                            terminal_velocity)
from ocean_current_core.times import epoch_seconds

FAST = replace(FloatParameters(), drift_s=600.0, surface_s=120.0)


def test_table_6_as_printed_cannot_rise_and_is_reballasted():
    p = FloatParameters()
    lo, hi = p.mass_window()
    assert lo == pytest.approx(1025.32 * 0.052884)
    assert hi == pytest.approx(1026.66 * (0.052734 + 100e-6))
    assert p.mass_kg > hi                          # 54.7 kg: heavier even with the oil out
    assert "outside the window" in p.check()[0]
    assert lo < p.effective_mass() < hi
    assert replace(p, ballast="as_given").effective_mass() == 54.7


def test_no_current_no_horizontal_motion():
    t = simulate(None, FAST, (20.0, 130.0), 0.0, 2, "spline", dt=2.0)
    assert not t.stopped
    assert all(r[3] == 0.0 and r[4] == 0.0 for r in t.rows)


def test_the_state_machine_goes_in_order_and_never_passes_the_dive_depth():
    t = simulate(None, FAST, (20.0, 130.0), 0.0, 3, "spline", dt=5.0, record_every=1.0)
    phases = [r[8] for r in t.rows]
    order = [p for k, p in enumerate(phases) if k == 0 or p != phases[k - 1]]
    assert order == ["descent", "drift", "ascent", "surface"] * 3 + ["end"]
    depths = [r[5] for r in t.rows]
    assert max(depths) == FAST.dive_depth_m and min(depths) == 0.0
    assert [c[0] for c in t.cycle_ends] == [1, 2, 3]
    # The drift is held at exactly the dive depth.
    assert {r[5] for r in t.rows if r[8] == "drift"} == {FAST.dive_depth_m}


def test_terminal_velocity_matches_the_analytic_balance():
    # Constant volume and density: one terminal velocity at every depth.
    p = replace(FloatParameters(), volume_100m_m3=0.052884, density_100m_kg_m3=1025.32)
    mass = 54.30
    z, w = 0.0, 0.0
    for _ in range(20000):
        z, w = rk4_vertical(p, mass, z, w, 0.0, p.drag_dive, 1.0)
    expected = math.sqrt(2 * (mass - 1025.32 * 0.052884) * 9.81 / (1025.32 * 0.77 * 0.77))
    assert w == pytest.approx(expected, rel=1e-9)
    assert terminal_velocity(p, mass, 50.0, 0.0, p.drag_dive) == pytest.approx(expected)
    # Rising with the oil out: the other drag coefficient.
    up = terminal_velocity(p, mass, 50.0, 1.0, p.drag_rise)
    assert up < 0 and abs(up) == pytest.approx(math.sqrt(
        2 * (1025.32 * (0.052884 + 1e-4) - mass) * 9.81 / (1025.32 * 0.46 * 0.77)))


def test_neutral_buoyancy_where_density_and_volume_say():
    p = FloatParameters()
    z_target = 60.0
    mass = p.density(z_target) * p.volume(z_target, 0.5)
    assert neutral_depth(p, mass, 0.5) == pytest.approx(z_target, abs=1e-9)
    # Independent: the root of (r0 + r1 z)(v0 + v1 z) = m with numpy.
    r1 = (p.density_100m_kg_m3 - p.density_surface_kg_m3) / 100
    v0 = p.volume_surface_m3 + 0.5 * p.oil_volume_m3
    v1 = (p.volume_100m_m3 - p.volume_surface_m3) / 100
    roots = np.roots([r1 * v1, p.density_surface_kg_m3 * v1 + r1 * v0,
                      p.density_surface_kg_m3 * v0 - mass])
    assert min(r for r in roots.real if r >= 0) == pytest.approx(z_target, abs=1e-6)
    z, w = z_target, 0.0
    for _ in range(1000):  # at the neutral depth it stays
        z, w = rk4_vertical(p, mass, z, w, 0.5, p.drag_dive, 1.0)
    assert z == pytest.approx(z_target, abs=1e-9) and abs(w) < 1e-12
    # Table 6's hull compresses faster than the water densifies: the balance is unstable,
    # a float put a little deeper keeps sinking, a little shallower keeps rising.
    for start, sign in ((z_target + 0.5, 1), (z_target - 0.5, -1)):
        z, w = start, 0.0
        for _ in range(600):
            z, w = rk4_vertical(p, mass, z, w, 0.5, p.drag_dive, 1.0)
        assert sign * (z - start) > 0.1


def test_uniform_current_drifts_u_v_times_t(tmp_path):
    u0, v0 = 0.3, -0.2
    u = np.full((1, 3, 5, 5), u0)
    p = write_grid(tmp_path / "uniform.nc", lon=np.linspace(125, 135, 5),
                   lat=np.linspace(15, 25, 5), depth=[0.0, 100.0, 200.0], u=u,
                   v=np.full_like(u, v0), dtype="f8")
    db = CurrentDatabase(tmp_path / "u.db", create=True)
    db.ingest([str(p)])
    current = TimeVaryingCurrent(db, "none")
    t = simulate(current, FAST, (20.0, 130.0), epoch_seconds(db.times()[0]), 2, "spline",
                 dt=2.0)
    assert not t.stopped, t.stopped
    end = t.rows[-1]
    assert end[3] == pytest.approx(u0 * end[0], rel=1e-9)
    assert end[4] == pytest.approx(v0 * end[0], rel=1e-9)
    db.close()


def test_parameters_from_yaml(tmp_path):
    f = tmp_path / "float.yaml"
    f.write_text("mass_kg: 54.23\ndive_depth_m: 80\ndrift_s: 100\n")
    p = load_parameters(str(f))
    assert p.mass_kg == 54.23 and p.dive_depth_m == 80 and p.drift_s == 100
    lo, hi = p.mass_window()
    assert lo < 54.23 < hi  # inside the working window: taken as it is, nothing to report
    assert p.effective_mass() == 54.23 and p.check() == []
    f.write_text("mass_kg: 60.0\n")  # too heavy to rise: re-ballasted to the window's middle
    heavy = load_parameters(str(f))
    assert heavy.effective_mass() == pytest.approx(0.5 * sum(heavy.mass_window()), rel=1e-15)
    assert "outside the window" in heavy.check()[0]
    f.write_text("mass: 3\n")
    with pytest.raises(ConfigError, match="unknown float parameter"):
        load_parameters(str(f))
    f.write_text("area_m2: -1\n")
    with pytest.raises(ConfigError, match="area_m2 must be positive"):
        load_parameters(str(f))
    assert Phase("drift") is Phase.DRIFT


class SolidBodyRotation:
    """An analytic current: solid-body rotation at ``omega`` (rad/s) about a centre given in
    metres east/north of the origin, in the origin's local plane (positions converted with the
    project's exact spherical inverse). Any point's trajectory is a circle, known exactly."""

    def __init__(self, origin, omega, centre):
        self.origin, self.omega, self.centre = origin, omega, centre

    def velocity(self, lat, lon, depth, epoch, method):
        from ocean_current_core.geodesy import geographic_to_offset
        e, n = geographic_to_offset(*self.origin, lat, lon, "spherical")
        ce, cn = self.centre
        return -self.omega * (n - cn), self.omega * (e - ce)

    def exact(self, t):
        ce, cn = self.centre
        r, a = math.hypot(-ce, -cn), math.atan2(-cn, -ce)  # the float starts at the origin
        return ce + r * math.cos(a + self.omega * t), cn + r * math.sin(a + self.omega * t)


def test_the_drift_is_fourth_order_in_the_step_in_a_smooth_analytic_current():
    origin = (20.0, 130.0)
    flow = SolidBodyRotation(origin, omega=2 * math.pi / (3 * 3600.0), centre=(1500.0, -800.0))
    params = replace(FloatParameters(), drift_s=3600.0, surface_s=600.0)
    errors = {}
    for dt in (240.0, 120.0, 60.0):
        t = simulate(flow, params, origin, 0.0, 1, "spline", dt=dt, record_every=1e9)
        assert not t.stopped
        end = t.rows[-1]
        e, n = flow.exact(end[0])
        errors[dt] = math.hypot(end[3] - e, end[4] - n)
    # Halving the step divides the error by about 2**4 = 16 (Euler would give 2, midpoint 4).
    for big, small in ((240.0, 120.0), (120.0, 60.0)):
        ratio = errors[big] / errors[small]
        assert 11.0 < ratio < 22.0, errors
    assert errors[60.0] < 1e-2  # metres, after a cycle of several kilometres

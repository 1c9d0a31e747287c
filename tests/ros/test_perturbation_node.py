"""The node's perturbations (issue 21, part 3): each vehicle's published current is the field's
plus its own process (``ocean_current_core.perturbation``), advanced by the poses' stamps, the
same numbers an offline ``Perturbation`` of the same settings and name draws; the services
answer the field without it; bad values are refused with the old settings kept."""

from __future__ import annotations

import re

import pytest
from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3
from test_fleet import pose, warm
from test_node_inprocess import InProcess
from test_node_inprocess import small_dbs as small_dbs  # noqa: F401 - the fixture, shared
from test_node_parameters import run_node
from test_ros_node import params_file

from ocean_current_core.perturbation import Perturbation, PerturbationSettings
from ocean_current_msgs.srv import QueryCurrent

pytestmark = pytest.mark.slow  # every test here starts rclpy

FIELD = (0.5, -0.25)  # the small steady database's current everywhere (m/s)
# Stamps after the warm-up's (1 s): steps of 1, 2, 0 (the same stamp), 7 s, then back (a
# simulation reset: the process starts over) and on.
STAMPS = [(100, 0), (101, 0), (103, 0), (103, 0), (110, 500_000_000), (50, 0), (51, 0)]


def offline(settings: PerturbationSettings, vehicle: str) -> list[tuple[float, float, float]]:
    """What the vehicle's process gives at the warm-up's stamp and then at STAMPS."""
    p = Perturbation(settings, vehicle)
    p.at(1.0)
    return [p.at(sec + 1e-9 * ns) for sec, ns in STAMPS]


def test_each_vehicle_gets_its_own_seeded_process_and_the_services_none(small_dbs):
    params = {"perturbation": "ou", "noise_seed": 7, "noise_mu": 0.5,
              "noise_sigma": [0.1, 0.2, 0.05]}
    rig = InProcess(small_dbs["one"], method="trilinear", vehicles=["auv1", "auv2"],
                    vector3_topic="current_vector", **params)
    try:
        n = rig.client.node
        pubs = {v: n.create_publisher(PoseStamped, f"/{v}/pose", 100) for v in ("auv1", "auv2")}
        twists = {v: rig.client.collect(TwistStamped, f"/{v}/current_velocity")[0]
                  for v in pubs}
        vectors = {v: rig.client.collect(Vector3, f"/{v}/current_vector")[0] for v in pubs}
        for v, pub in pubs.items():
            warm(rig, pub, twists[v])
        assert rig.client.wait_for(lambda: all(len(vectors[v]) == len(twists[v]) for v in pubs))
        first = {v: len(twists[v]) for v in pubs}
        for v, pub in pubs.items():
            assert twists[v][-1].twist.linear.x == pytest.approx(FIELD[0], abs=1e-12)  # 0 at
            for sec, ns in STAMPS:                                              # the first
                pub.publish(pose(0.0, 0.0, -20.0, sec=sec, nanosec=ns))
        assert rig.client.wait_for(lambda: all(len(twists[v]) == first[v] + len(STAMPS) and
                                               len(vectors[v]) == first[v] + len(STAMPS)
                                               for v in pubs))
        settings = PerturbationSettings.from_values("ou", 7, mu=0.5, sigma=[0.1, 0.2, 0.05])
        for v in pubs:
            want = offline(settings, v)
            got_t = [m.twist.linear for m in twists[v][first[v]:]]
            got_v = vectors[v][first[v]:]
            for k, (de, dn, du) in enumerate(want):
                assert (got_t[k].x - FIELD[0], got_t[k].y - FIELD[1], got_t[k].z) == \
                    pytest.approx((de, dn, du), abs=1e-12), (v, k)
                assert (got_v[k].x, got_v[k].y, got_v[k].z) == \
                    (got_t[k].x, got_t[k].y, got_t[k].z)
            assert want[2] == want[3] and want[5] == (0.0, 0.0, 0.0)  # zero step; reset
            assert len({w for w in want if w != (0.0, 0.0, 0.0)}) >= 4  # noise, not zeros
        # Two vehicles, two streams.
        assert offline(settings, "auv1") != offline(settings, "auv2")
        st = rig.node.status()
        assert st["perturbation"] == {"perturbation": "ou", "noise_seed": 7,
                                      "noise_mu": [0.5] * 3, "noise_sigma": [0.1, 0.2, 0.05]}
        assert all(st["vehicles"][v]["perturbation_resets"] == 1 for v in pubs)
        # The services answer the field itself.
        r = rig.client.call(rig.query, QueryCurrent.Request(latitude=29.0, longitude=117.5,
                                                            depth=20.0))
        assert r.success and (r.velocity.x, r.velocity.y) == pytest.approx(FIELD, abs=1e-12)
    finally:
        rig.close()


def test_bad_noise_values_are_refused_at_run_time_and_the_old_kept(small_dbs):
    rig = InProcess(small_dbs["one"], method="trilinear", perturbation="gauss_markov",
                    noise_amp=0.05, noise_mu=0.2)
    try:
        before = rig.node.status()["perturbation"]
        for values, says in (
                ({"noise_mu": 1.5}, r"noise_mu 1\.5 is out of range: 0 <= noise_mu <= 1 for "
                                    r"gauss_markov"),
                ({"noise_amp": -0.1}, r"noise_amp -0\.1 is out of range"),
                ({"noise_min": 0.5}, r"noise_min 0\.5 and noise_max 1\.0 do not hold 0"),
                ({"noise_amp": [0.1, 0.2]}, r"noise_amp has 2 values: give one"),
                ({"noise_sigma": float("nan")}, r"noise_sigma nan is not finite"),
                ({"perturbation": "pink"}, r"perturbation 'pink' is not known"),
                ({"noise_amp": "loud"}, r"parameter noise_amp: 'loud' is a string; it must "
                                        r"be a number or a list of three")):
            res = rig.set(**values)
            assert not res[0].successful and re.search(says, res[0].reason), \
                (values, res[0].reason)
            assert rig.node.status()["perturbation"] == before, values
        # A good change is taken, per component; a model's own range follows the model; and
        # "none" turns it off.
        assert rig.set(noise_amp=[0.1, 0.0, 0.0])[0].successful
        assert rig.node.status()["perturbation"]["noise_amp"] == [0.1, 0.0, 0.0]
        assert rig.set(noise_mu=0.0)[0].successful  # gauss_markov: 0 <= mu <= 1
        assert rig.set(perturbation="ou")[0].reason.startswith("noise_mu 0.0 is out of range: "
                                                               "noise_mu > 0 for ou")
        assert rig.set(noise_mu=0.3)[0].successful and rig.set(perturbation="ou")[0].successful
        assert rig.node.status()["perturbation"]["perturbation"] == "ou"
        assert rig.set(perturbation="none")[0].successful
        assert rig.node.status()["perturbation"] == {"perturbation": "none"}
        got = rig.client.collect(TwistStamped, "/current_velocity")[0]
        warm(rig, rig.pub, got)
        for sec in (2, 3, 5):
            rig.pose(0.0, 0.0, -20.0, sec=sec)
        assert rig.client.wait_for(lambda: len(got) >= 4)
        assert all((m.twist.linear.x, m.twist.linear.y, m.twist.linear.z) ==
                   pytest.approx((*FIELD, 0.0), abs=1e-12) for m in got)
    finally:
        rig.close()


def test_a_bad_noise_value_at_start_up_exits_2_in_one_line(tmp_path, default_db_path):
    path = params_file(tmp_path, default_db_path, perturbation="ou", noise_mu=0.0)
    r = run_node(["--params-file", path])
    lines = [x for x in (r.stderr + r.stdout).splitlines() if x.strip() and
             not re.search(r"\[RTPS_\w+ (Error|Warning)\]", x)]
    assert r.returncode == 2, (r.returncode, lines[-5:])
    assert len(lines) == 1 and re.fullmatch(
        r"current_node: error: noise_mu 0\.0 is out of range: noise_mu > 0 for ou \(a rate, "
        r"1/s\)", lines[0]), lines

"""Perturbations (issue 21): UUV Simulator's Gauss-Markov update and an exact Ornstein-Uhlenbeck
process, seeded per vehicle and advanced by stamps, against the theory with bounds from the
sample size.

How the bounds are derived. A process at a constant step is an AR(1) series
``x[i+1] = a x[i] + e[i]`` (``e`` independent, identically distributed, mean 0), of stationary
variance ``s2`` and autocorrelation ``rho(k) = a**k``. For ``n`` samples:

* the sample mean: ``Var(mean) = s2 / n**2 * sum_ij a**|i-j|  ~  s2 / n * (1 + a) / (1 - a)``
  (the sum over ``k = i - j`` of ``a**|k|`` is ``(1 + a) / (1 - a)``);
* the sample variance (Bartlett; Brockwell & Davis, Proposition 7.3.1, for a linear process):
  ``n Var(c0) -> (eta - 3) s2**2 + 2 sum_k gamma(k)**2 = (eta - 3) s2**2
  + 2 s2**2 (1 + a**2) / (1 - a**2)``, ``eta`` the innovations' kurtosis: 3 for ou's Gaussian
  ones, 1.8 for gauss_markov's uniform ones, so the Gaussian value ``2 s2**2 (1 + a**2) /
  (1 - a**2) / n`` is exact for ou and an upper bound for gauss_markov;
* the lag-k sample autocorrelation (Bartlett's formula, whatever the innovations' kurtosis):
  ``n Var(r_k) -> sum_{m>=1} (rho(m+k) + rho(m-k) - 2 rho(k) rho(m))**2 = (1 + a**2)
  (1 - a**2k) / (1 - a**2) - 2 k a**2k`` (the closed form checked against the sum in
  ``test_bartletts_closed_form_is_the_sum``).

Each estimate must lie within ``Z = 5`` standard errors of the theory (a false alarm ~6e-7 per
check; the streams are seeded, so a run is repeatable anyway). The parameters keep
``a <= 0.95`` so that the O(1/n) bias of the estimates stays below a standard error.

At irregular steps (ou only) the series is not AR(1) with one ``a``, and the checks are exact
instead, conditional on the stamps: the samples are Gaussian with covariance
``s2 exp(-mu |t_i - t_j|)``, so ``Var(mean) = s2 / n**2 sum_ij exp(-mu |t_i - t_j|)`` and
``Var(mean of x**2) = 2 s2**2 / n**2 sum_ij exp(-2 mu |t_i - t_j|)`` (computed by the
recursion ``c_j = a_j (1 + c_{j-1})`` over the steps' factors), and over non-overlapping
pairs at lags ``tau`` (k steps apart), ``z = (x(t + tau) - exp(-mu tau) x(t)) / (sigma
sqrt(1 - exp(-2 mu tau)))`` are independent N(0, 1) given the ``x(t)``: their mean is within
``Z / sqrt(m)``, their mean square within ``Z sqrt(2 / m)`` of 1, and ``sum z x / sqrt(sum
x**2)`` (the conditional mean's slope, standardised) within ``Z`` of 0.

``test_the_checks_reject_wrong_discretisations`` feeds the same checks series made with the
usual mistakes (noise scaled with ``sqrt(dt)``, Euler's ``a = 1 - mu dt`` for ou, one mean
step for irregular stamps) and requires each to fail.
"""

from __future__ import annotations

import array
import dataclasses
import math

import numpy as np
import pytest
from scipy.signal import lfilter

import ocean_current_core.perturbation as perturbation
from ocean_current_core.errors import ConfigError, InvalidQueryError
from ocean_current_core.perturbation import (Perturbation, PerturbationSettings, vehicle_key,
                                             vehicle_stream)

Z = 5.0
N = 100_000
BURN = 1_000
LAGS = (1, 2, 5, 10)


def run(settings: PerturbationSettings, stamps, vehicle: str = "auv1") -> np.ndarray:
    """The offsets at the stamps, one ``at()`` per stamp (the node's path), shape (n, 3)."""
    p = Perturbation(settings, vehicle)
    return np.array([p.at(float(t)) for t in stamps])


def acf(x: np.ndarray, k: int) -> float:
    d = x - x.mean()
    return float(np.dot(d[:-k], d[k:]) / np.dot(d, d))


def bartlett(a: float, k: int) -> float:
    """n Var(r_k) of an AR(1) series of coefficient a."""
    return (1 + a * a) * (1 - a ** (2 * k)) / (1 - a * a) - 2 * k * a ** (2 * k)


def ar1_failures(x: np.ndarray, a: float, var: float) -> list[str]:
    """The checks of mean, variance and lag-k autocorrelation that a series fails (module
    docstring)."""
    n, fails = len(x), []
    se = math.sqrt(var / n * (1 + a) / (1 - a))
    if abs(x.mean()) > Z * se:
        fails.append(f"mean {x.mean():.4g} not within {Z} x {se:.3g} of 0")
    se = var * math.sqrt(2 / n * (1 + a * a) / (1 - a * a))
    if abs(x.var() - var) > Z * se:
        fails.append(f"variance {x.var():.4g} not within {Z} x {se:.3g} of {var:.4g}")
    for k in LAGS:
        se = math.sqrt(bartlett(a, k) / n)
        if abs(acf(x, k) - a ** k) > Z * se:
            fails.append(f"lag-{k} correlation {acf(x, k):.4g} not within {Z} x {se:.3g} of "
                         f"{a ** k:.4g}")
    return fails


def pair_sum(factors: np.ndarray) -> float:
    """sum_ij prod of the factors between i and j (i, j over len(factors) + 1 samples):
    n + 2 sum_j c_j, c_j = f_j (1 + c_{j-1})."""
    c, total = 0.0, 0.0
    for f in factors.tolist():
        c = f * (1.0 + c)
        total += c
    return len(factors) + 1 + 2 * total


def irregular_failures(x: np.ndarray, t: np.ndarray, mu: float, sigma: float) -> list[str]:
    """The exact checks at irregular stamps (module docstring)."""
    n, fails, var = len(x), [], sigma * sigma
    a = np.exp(-mu * np.diff(t))
    se = math.sqrt(var * pair_sum(a)) / n
    if abs(x.mean()) > Z * se:
        fails.append(f"mean {x.mean():.4g} not within {Z} x {se:.3g} of 0")
    se = math.sqrt(2 * var * var * pair_sum(a * a)) / n
    if abs(np.mean(x * x) - var) > Z * se:
        fails.append(f"mean square {np.mean(x * x):.4g} not within {Z} x {se:.3g} of {var:.4g}")
    for k in (1, 5, 20):
        x0, x1 = x[:-k:k], x[k::k]
        tau = t[k::k] - t[:-k:k]
        z = (x1 - np.exp(-mu * tau) * x0) / (sigma * np.sqrt(-np.expm1(-2 * mu * tau)))
        m = len(z)
        slope = float(np.dot(z, x0) / math.sqrt(np.dot(x0, x0)))
        if abs(z.mean()) > Z / math.sqrt(m):
            fails.append(f"lag {k}: residual mean {z.mean():.4g} not within {Z} / sqrt({m})")
        if abs(np.mean(z * z) - 1) > Z * math.sqrt(2 / m):
            fails.append(f"lag {k}: residual mean square {np.mean(z * z):.4g} not within "
                         f"{Z} x sqrt(2 / {m}) of 1")
        if abs(slope) > Z:
            fails.append(f"lag {k}: residuals' slope on x(t) {slope:.3g} standard errors")
    return fails


# The parameters of the statistical tests: per component, so each component is a test of its own.
GM = PerturbationSettings.from_values("gauss_markov", 11, amp=[0.2, 0.1, 0.05], mu=[1.0, 0.5, 0.8],
                                      low=-10.0, high=10.0)
GM_DT = 0.1  # s: a = 1 - mu dt = 0.9, 0.95, 0.92
OU = PerturbationSettings.from_values("ou", 12, mu=[0.5, 2.0, 1.0], sigma=[0.1, 0.05, 0.2])
OU_DT = 0.5  # s: a = exp(-mu dt) = 0.78, 0.37, 0.61


def test_bartletts_closed_form_is_the_sum():
    for a in (0.37, 0.9, 0.95):
        for k in LAGS:
            total = sum((a ** abs(m + k) + a ** abs(m - k) - 2 * a ** k * a ** m) ** 2
                        for m in range(1, 3000))
            assert bartlett(a, k) == pytest.approx(total, rel=1e-9)


def test_gauss_markov_unclamped_at_a_constant_step_has_uuvs_statistics():
    x = run(GM, GM_DT * np.arange(N + BURN))[BURN:]
    assert np.abs(x).max() < 10.0  # never clamped: the unclamped theory applies
    for c in range(3):
        a = 1 - GM.mu[c] * GM_DT
        var = GM.amp[c] ** 2 / (12 * (1 - a * a))
        assert ar1_failures(x[:, c], a, var) == [], c


def test_ou_at_a_constant_step_has_stationary_variance_sigma2_and_correlation_exp():
    x = run(OU, OU_DT * np.arange(N + BURN))[BURN:]
    for c in range(3):
        assert ar1_failures(x[:, c], math.exp(-OU.mu[c] * OU_DT), OU.sigma[c] ** 2) == [], c


def irregular_stamps(n: int, seed: int = 3) -> np.ndarray:
    steps = np.random.default_rng(seed).uniform(0.05, 1.5, n - 1)  # s
    return np.concatenate([[100.0], 100.0 + np.cumsum(steps)])


def test_ou_at_irregular_steps_has_the_right_variance_and_correlation_at_each_lag():
    t = irregular_stamps(N + BURN)
    x = run(OU, t)[BURN:]
    t = t[BURN:]
    for c in range(3):
        assert irregular_failures(x[:, c], t, OU.mu[c], OU.sigma[c]) == [], c


def test_the_checks_reject_wrong_discretisations():
    """The same checks, on series made with the usual mistakes, fail: so they can."""
    rng = np.random.default_rng(5)
    # gauss_markov with its noise scaled with sqrt(dt) (a continuous-time reading of noise_amp)
    mu, amp, dt = 1.0, 0.2, GM_DT
    a = 1 - mu * dt
    e = amp * math.sqrt(dt) * (rng.random(N + BURN) - 0.5)
    wrong = lfilter([1.0], [1.0, -a], e)[BURN:]
    assert any("variance" in f for f in ar1_failures(wrong, a, amp ** 2 / (12 * (1 - a * a))))
    # ou with Euler's a = 1 - mu dt (and its noise sigma sqrt(1 - a^2) or sigma sqrt(2 mu dt))
    mu, sigma, dt = 0.5, 0.1, OU_DT
    exact = math.exp(-mu * dt)
    euler = 1 - mu * dt
    for noise in (sigma * math.sqrt(1 - euler ** 2), sigma * math.sqrt(2 * mu * dt)):
        wrong = lfilter([1.0], [1.0, -euler], noise * rng.standard_normal(N + BURN))[BURN:]
        assert ar1_failures(wrong, exact, sigma ** 2) != []
    # the right recursion, made the same way, passes (the checks are not merely strict)
    right = lfilter([1.0], [1.0, -exact], sigma * math.sqrt(1 - exact ** 2)
                    * rng.standard_normal(N + BURN))[BURN:]
    assert ar1_failures(right, exact, sigma ** 2) == []
    # ou at irregular stamps with Euler's a, or with the mean step's a for every step
    t = irregular_stamps(N // 4)
    steps = np.diff(t)
    for a_of in (lambda h: 1 - mu * h, lambda h: np.full_like(h, math.exp(-mu * steps.mean()))):
        a = a_of(steps)
        x = np.zeros(len(t))
        for i, (ai, z) in enumerate(zip(a.tolist(), rng.standard_normal(len(steps)).tolist())):
            x[i + 1] = ai * x[i] + sigma * math.sqrt(max(1 - ai * ai, 0.0)) * z
        assert irregular_failures(x[BURN:], t[BURN:], mu, sigma) != []


def uuv_reference(settings: PerturbationSettings, stamps: np.ndarray, vehicle: str) -> np.ndarray:
    """UUV Simulator's GaussMarkovProcess::Update written out again, per component, on the
    vehicle's stream drawn in one go (three numbers a step: east, north, up)."""
    u = vehicle_stream(settings.seed, vehicle).random((len(stamps), 3))
    out = np.zeros((len(stamps), 3))
    for c in range(3):
        var, last = 0.0, float(stamps[0])
        for i in range(1, len(stamps)):
            step = float(stamps[i]) - last
            var = (1 - step * settings.mu[c]) * var + settings.amp[c] * (u[i - 1, c] - 0.5)
            if var >= settings.high[c]:
                var = settings.high[c]
            if var <= settings.low[c]:
                var = settings.low[c]
            last = float(stamps[i])
            out[i, c] = var
    return out


def test_gauss_markov_is_uuvs_update_with_clamping_and_stays_within_its_limits():
    settings = PerturbationSettings.from_values("gauss_markov", 21, amp=[0.5, 0.3, 0.4],
                                                mu=[0.1, 0.0, 1.0], low=[-0.2, -0.1, -0.3],
                                                high=[0.3, 0.1, 0.0])
    stamps = irregular_stamps(20_000, seed=8) / 10.0
    x = run(settings, stamps, "glider")
    assert np.array_equal(x, uuv_reference(settings, stamps, "glider"))
    for c in range(3):
        assert x[:, c].min() >= settings.low[c] and x[:, c].max() <= settings.high[c]
        # the limits are reached (the clamping is exercised, not vacuous)
        assert (x[:, c] == settings.low[c]).sum() > 10 and (x[:, c] == settings.high[c]).sum() > 10


def test_ou_is_the_exact_recursion_on_the_vehicles_stream():
    stamps = irregular_stamps(5_000, seed=9)
    x = run(OU, stamps, "auv7")
    n = vehicle_stream(OU.seed, "auv7").standard_normal((len(stamps), 3))
    ref = np.zeros_like(x)
    for i in range(1, len(stamps)):
        a = np.exp(-np.array(OU.mu) * (stamps[i] - stamps[i - 1]))
        ref[i] = a * ref[i - 1] + np.array(OU.sigma) * np.sqrt(1 - a * a) * n[i - 1]
    np.testing.assert_allclose(x, ref, rtol=1e-9, atol=1e-15)


def test_two_runs_with_one_seed_are_bit_identical():
    stamps = np.concatenate([irregular_stamps(3_000, seed=1), irregular_stamps(2_000, seed=2)])
    for settings in (GM, OU):
        first, second = run(settings, stamps, "auv1"), run(settings, stamps, "auv1")
        assert first.tobytes() == second.tobytes()
        other_seed = dataclasses.replace(settings, seed=settings.seed + 1)
        assert not np.array_equal(first, run(other_seed, stamps, "auv1"))


def test_the_stream_is_the_seed_and_a_stable_hash_of_the_name():
    # The same in every process (Python's hash() of a str changes with PYTHONHASHSEED).
    assert vehicle_key("auv1") == 15191920363112297871
    assert vehicle_key("") == 1449310910991872227
    expected = np.random.Generator(np.random.PCG64(np.random.SeedSequence(
        [7, 15191920363112297871]))).standard_normal(3)
    settings = PerturbationSettings.from_values("ou", 7, mu=1.0, sigma=1.0)
    p = Perturbation(settings, "auv1")
    p.at(0.0)
    a = math.exp(-1.0)
    np.testing.assert_allclose(p.at(1.0), math.sqrt(1 - a * a) * expected, rtol=1e-12)


def test_vehicles_have_independent_streams():
    stamps = OU_DT * np.arange(N // 2)
    x1, x2 = run(OU, stamps, "auv1"), run(OU, stamps, "auv2")
    for c in range(3):
        a = math.exp(-OU.mu[c] * OU_DT)
        z1 = x1[1:, c] - a * x1[:-1, c]  # the innovations, independent N(0, s) within a stream
        z2 = x2[1:, c] - a * x2[:-1, c]
        r = float(np.corrcoef(z1, z2)[0, 1])
        assert abs(r) < Z / math.sqrt(len(z1)), (c, r)
    assert not np.array_equal(x1[1], x2[1])


def test_adding_a_vehicle_changes_no_other_vehicles_noise():
    stamps = irregular_stamps(2_000, seed=4)
    alone = run(GM, stamps, "auv1")
    fleet = {name: Perturbation(GM, name) for name in ("auv0", "auv1", "auv2")}
    together = []
    for t in stamps:
        for name in ("auv2", "auv0"):
            fleet[name].at(float(t) + 0.01)
        together.append(fleet["auv1"].at(float(t)))
    assert np.array(together).tobytes() == alone.tobytes()


@pytest.mark.parametrize("settings", [GM, OU], ids=["gauss_markov", "ou"])
def test_a_stamp_earlier_than_the_last_starts_over_and_is_counted(settings):
    p = Perturbation(settings, "auv1")
    first = [p.at(t) for t in (10.0, 11.0, 12.0, 13.0)]
    assert first[0] == (0.0, 0.0, 0.0) and first[1] != (0.0, 0.0, 0.0) and p.resets == 0
    assert p.at(5.0) == (0.0, 0.0, 0.0)
    assert p.resets == 1
    # from there as a new process: the same steps give the first run's values again
    assert [p.at(t) for t in (6.0, 7.0, 8.0)] == first[1:]
    p.at(7.5)
    assert p.resets == 2
    p.reset()  # the node's own reset (a clock jump): not counted
    assert p.resets == 2 and p.at(100.0) == (0.0, 0.0, 0.0) and p.at(101.0) == first[1]


@pytest.mark.parametrize("settings", [GM, OU], ids=["gauss_markov", "ou"])
def test_a_step_of_zero_leaves_the_value_unchanged_and_draws_nothing(settings):
    p = Perturbation(settings, "auv1")
    values = [p.at(t) for t in (0.0, 0.5, 0.5, 0.5, 1.0, 1.0, 1.5)]
    assert values[1] == values[2] == values[3] and values[4] == values[5]
    q = Perturbation(settings, "auv1")
    assert [q.at(t) for t in (0.0, 0.5, 1.0, 1.5)] == [values[0], values[1], values[4], values[6]]
    assert p.resets == 0


def test_a_stamp_that_is_not_finite_is_refused_and_changes_nothing():
    p = Perturbation(OU, "auv1")
    q = Perturbation(OU, "auv1")
    for t in (0.0, 1.0):
        p.at(t), q.at(t)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(InvalidQueryError, match=r"^stamp (nan|inf|-inf) s is not finite"):
            p.at(bad)
    assert p.at(2.0) == q.at(2.0) and p.resets == 0


def test_none_is_zero_and_draws_nothing(monkeypatch):
    class NoDraws:
        def __getattr__(self, name):
            raise AssertionError(f"the stream was used ({name}) for perturbation none")

    monkeypatch.setattr(perturbation, "vehicle_stream", lambda seed, vehicle: NoDraws())
    p = Perturbation(PerturbationSettings.from_values("none", 3, amp=1.0, sigma=1.0), "auv1")
    assert {p.at(t) for t in (0.0, 1.0, 0.5, 0.5, 2.0)} == {(0.0, 0.0, 0.0)}


def test_shared_or_per_component_values():
    s = PerturbationSettings.from_values("gauss_markov", 1, amp=0.1, mu=[0.2, 0.3, 0.4],
                                         low=(-1, -2, -3), high=2)
    assert s.amp == (0.1, 0.1, 0.1) and s.mu == (0.2, 0.3, 0.4)
    assert s.low == (-1.0, -2.0, -3.0) and s.high == (2.0, 2.0, 2.0)
    assert all(isinstance(v, float) for v in s.low + s.high)
    # as rclpy gives a DOUBLE_ARRAY (array.array), and numpy's arrays and scalars
    t = PerturbationSettings.from_values("gauss_markov", 1, amp=np.float64(0.1),
                                         mu=array.array("d", [0.2, 0.3, 0.4]),
                                         low=np.array([-1, -2, -3]), high=np.int64(2))
    assert t == s and all(type(v) is float for v in t.amp + t.mu + t.low + t.high)
    assert PerturbationSettings() == PerturbationSettings.from_values()
    assert s.describe() == {"perturbation": "gauss_markov", "noise_seed": 1,
                            "noise_amp": [0.1, 0.1, 0.1], "noise_mu": [0.2, 0.3, 0.4],
                            "noise_min": [-1.0, -2.0, -3.0], "noise_max": [2.0, 2.0, 2.0]}
    assert OU.describe() == {"perturbation": "ou", "noise_seed": 12, "noise_mu": [0.5, 2.0, 1.0],
                             "noise_sigma": [0.1, 0.05, 0.2]}
    assert PerturbationSettings().describe() == {"perturbation": "none"}
    # the edges of the ranges are accepted
    PerturbationSettings.from_values("gauss_markov", 0, amp=0.0, mu=[0.0, 1.0, 0.5], low=0.0)
    PerturbationSettings.from_values("gauss_markov", 0, high=0.0)
    PerturbationSettings.from_values("ou", 2 ** 63 - 1, mu=1e-9, sigma=0.0)


BAD = [
    ({"model": "brownian"}, r"perturbation 'brownian' is not known: none, gauss_markov or ou"),
    ({"seed": -1}, r"noise_seed -1 is not an integer >= 0"),
    ({"seed": 1.5}, r"noise_seed 1.5 is not an integer >= 0"),
    ({"seed": True}, r"noise_seed True is not an integer >= 0"),
    ({"model": "gauss_markov", "amp": math.nan}, r"noise_amp nan is not finite"),
    ({"model": "ou", "mu": math.inf}, r"noise_mu inf is not finite"),
    ({"model": "gauss_markov", "low": -math.inf}, r"noise_min -inf is not finite"),
    ({"model": "none", "sigma": math.nan}, r"noise_sigma nan is not finite"),
    ({"model": "ou", "high": [1.0, math.inf, 1.0]}, r"noise_max inf \(north\) is not finite"),
    ({"model": "gauss_markov", "amp": [0.1, math.nan, 0.1]},
     r"noise_amp nan \(north\) is not finite"),
    ({"model": "gauss_markov", "mu": 1.5},
     r"noise_mu 1.5 is out of range: 0 <= noise_mu <= 1 for gauss_markov"),
    ({"model": "gauss_markov", "mu": [0.5, 0.5, -0.1]},
     r"noise_mu -0.1 \(up\) is out of range: 0 <= noise_mu <= 1 for gauss_markov"),
    ({"model": "gauss_markov", "amp": -0.1},
     r"noise_amp -0.1 is out of range: noise_amp >= 0 for gauss_markov"),
    ({"model": "gauss_markov", "low": 0.5, "high": 0.2},
     r"noise_min 0.5 is not below noise_max 0.2: gauss_markov needs noise_min < noise_max"),
    ({"model": "gauss_markov", "low": 0.0, "high": 0.0},
     r"noise_min 0.0 is not below noise_max 0.0"),
    ({"model": "gauss_markov", "low": 0.1, "high": 0.5},
     r"noise_min 0.1 and noise_max 0.5 do not hold 0, where the process starts"),
    ({"model": "gauss_markov", "high": [1.0, -0.5, 1.0]},
     r"noise_min -1.0 and noise_max -0.5 \(north\) do not hold 0"),
    ({"model": "ou", "mu": 0.0}, r"noise_mu 0.0 is out of range: noise_mu > 0 for ou"),
    ({"model": "ou", "mu": [1.0, -1.0, 1.0]},
     r"noise_mu -1.0 \(north\) is out of range: noise_mu > 0 for ou"),
    ({"model": "ou", "sigma": -0.1}, r"noise_sigma -0.1 is out of range: noise_sigma >= 0"),
    ({"amp": [0.1, 0.2]}, r"noise_amp has 2 values: give one \(for east, north and up\) or three"),
    ({"sigma": []}, r"noise_sigma has 0 values"),
    ({"amp": "0.1"}, r"noise_amp '0.1' is not a number"),
    ({"mu": [0.1, None, 0.1]}, r"noise_mu None is not a number"),
    ({"low": True}, r"noise_min True is not a number"),
]


@pytest.mark.parametrize("kwargs, message", BAD, ids=[m[:40] for _, m in BAD])
def test_every_bad_value_is_refused_with_one_line_naming_it(kwargs, message):
    with pytest.raises(ConfigError, match="^" + message) as refused:
        PerturbationSettings.from_values(**kwargs)
    assert "\n" not in str(refused.value)


def test_a_perturbation_is_never_built_from_unchecked_settings():
    with pytest.raises(ConfigError, match=r"noise_mu 2.0 is out of range"):
        Perturbation(PerturbationSettings("gauss_markov", 0, mu=(2.0, 2.0, 2.0)), "auv1")
    with pytest.raises(ConfigError, match=r"noise_amp \(0.1, 0.2\) is not three values"):
        PerturbationSettings("gauss_markov", amp=(0.1, 0.2)).check()  # type: ignore[arg-type]

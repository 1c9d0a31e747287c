"""Perturbations of the current: a seeded random offset per vehicle, advanced by the poses'
stamps (never the wall clock), added by the node to the interpolated current (issue 21).

Two models, each one independent process per component (east, north, up), in m/s:

* ``gauss_markov``: UUV Simulator's and DAVE's discrete update (``GaussMarkovProcess::Update``
  in ``gauss_markov_process.cc``), ``x = (1 - dt * mu) * x + noise_amp * (U(0, 1) - 0.5)``
  then clamped to ``[noise_min, noise_max]``: the noise is not scaled with ``dt``, so a
  parameter set taken from a UUV world gives the same statistics at the same step. Unclamped
  at a constant step its stationary variance is ``noise_amp**2 / (12 * (1 - a**2))`` with
  ``a = 1 - mu * dt``, and its lag-k correlation ``a**k``.
* ``ou``: an Ornstein-Uhlenbeck process of rate ``noise_mu`` (1/s) and stationary standard
  deviation ``noise_sigma`` (m/s), discretised exactly for any step: ``a = exp(-mu * dt)``,
  ``x = a * x + sigma * sqrt(1 - a**2) * N(0, 1)``, so irregular stamps give the right
  statistics (variance ``sigma**2``, correlation ``exp(-mu * lag)``).
* ``none``: always ``(0, 0, 0)``, nothing drawn.

The random stream of a vehicle is ``numpy.random.Generator(PCG64(SeedSequence([seed, key])))``
with ``key`` a stable hash of the vehicle's name (:func:`vehicle_key`: the first 8 bytes of its
UTF-8 SHA-256, little-endian), so a vehicle's noise depends on the seed and its name only:
adding or removing a vehicle changes no other's. The three components share that one stream in
a fixed order: every step draws exactly three numbers, east, north, up (``random(3)`` for
``gauss_markov``, ``standard_normal(3)`` for ``ou``), also for a component whose amplitude is 0.
"""

from __future__ import annotations

import hashlib
import math
import numbers
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError, InvalidQueryError

MODELS = ("none", "gauss_markov", "ou")
COMPONENTS = ("east", "north", "up")
# The settings' fields and the node's parameters that set them.
PARAMETERS = {"amp": "noise_amp", "mu": "noise_mu", "low": "noise_min", "high": "noise_max",
              "sigma": "noise_sigma"}
# Defaults: no noise until an amplitude is given. UUV's GaussMarkovProcess starts with
# min -1, max 1, noise 0 and mu 0; mu is 0.1 here so that each model is valid as it is
# switched on (ou needs a rate > 0).
DEFAULTS = {"amp": 0.0, "mu": 0.1, "low": -1.0, "high": 1.0, "sigma": 0.0}

Triple = tuple[float, float, float]
ZERO: Triple = (0.0, 0.0, 0.0)
BLOCK = 256  # steps drawn at a time (the values are the same as one step at a time)


def _triple(name: str, value: object) -> Triple:
    """One value for all three components, or three (east, north, up: a list, a tuple, an
    ``array.array`` as rclpy gives a DOUBLE_ARRAY, a numpy array), as floats."""
    parameter = PARAMETERS[name]
    if isinstance(value, Iterable) and not isinstance(value, (str, bytes)):
        values: list[object] = list(value)
    else:
        values = [value]
    if len(values) == 1:
        values = values * 3
    if len(values) != 3:
        raise ConfigError(f"{parameter} has {len(values)} values: give one (for east, north and "
                          f"up) or three (east, north, up)")
    floats = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise ConfigError(f"{parameter} {v!r} is not a number: give a float in m/s or 1/s, "
                              f"or a list of three")
        floats.append(float(v))
    return (floats[0], floats[1], floats[2])


@dataclass(frozen=True)
class PerturbationSettings:
    """What the node's perturbation parameters say: the model (``none``, ``gauss_markov``,
    ``ou``), the seed (``noise_seed``, an integer >= 0) and per component (east, north, up):
    ``amp`` (``noise_amp``, m/s), ``mu`` (``noise_mu``, 1/s, both models), ``low``/``high``
    (``noise_min``/``noise_max``, m/s, gauss_markov) and ``sigma`` (``noise_sigma``, m/s, ou).
    Build it with :meth:`from_values`, which checks it."""

    model: str = "none"
    seed: int = 0
    amp: Triple = (DEFAULTS["amp"],) * 3
    mu: Triple = (DEFAULTS["mu"],) * 3
    low: Triple = (DEFAULTS["low"],) * 3
    high: Triple = (DEFAULTS["high"],) * 3
    sigma: Triple = (DEFAULTS["sigma"],) * 3

    @classmethod
    def from_values(cls, model: str = "none", seed: int = 0, *,
                    amp: float | Sequence[float] = DEFAULTS["amp"],
                    mu: float | Sequence[float] = DEFAULTS["mu"],
                    low: float | Sequence[float] = DEFAULTS["low"],
                    high: float | Sequence[float] = DEFAULTS["high"],
                    sigma: float | Sequence[float] = DEFAULTS["sigma"]) -> PerturbationSettings:
        """Settings from shared or per-component values (a float for all three components or
        a sequence of three: east, north, up), checked (:meth:`check`); a ``ConfigError``
        naming the parameter, the value and the range otherwise."""
        settings = cls(model, seed, _triple("amp", amp), _triple("mu", mu), _triple("low", low),
                       _triple("high", high), _triple("sigma", sigma))
        settings.check()
        return settings

    def check(self) -> None:
        """Raise a one-line ``ConfigError`` naming the parameter, its value and the range, for
        an unknown model, a seed that is not an integer >= 0, any value that is not finite
        (every model) and, for the model chosen, a value out of its range: gauss_markov as UUV
        Simulator's ``GaussMarkovProcess::SetModel`` (mu in [0, 1], noise >= 0, min < max, and
        min <= 0 <= max: the process starts at 0, its mean there, which SetModel wants within
        the limits); ou: mu > 0, sigma >= 0."""
        if self.model not in MODELS:
            raise ConfigError(f"perturbation {self.model!r} is not known: none, gauss_markov "
                              f"or ou")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"noise_seed {self.seed!r} is not an integer >= 0 (the seed of "
                              f"numpy's SeedSequence)")
        for name in PARAMETERS:
            values = self._values(name)
            if not isinstance(values, tuple) or len(values) != 3:
                raise ConfigError(f"{PARAMETERS[name]} {values!r} is not three values (east, "
                                  f"north, up): build the settings with from_values")
            for k, v in enumerate(values):
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise ConfigError(f"{PARAMETERS[name]} {v!r} is not a number: give a float "
                                      f"in m/s or 1/s, or a list of three")
                if not math.isfinite(v):
                    raise ConfigError(f"{PARAMETERS[name]} {v!r}{_where(values, k)} is not "
                                      f"finite: give a finite number")
        if self.model == "gauss_markov":
            self._check_gauss_markov()
        elif self.model == "ou":
            self._check_in(self.mu, "mu", lambda v: v > 0,
                           "noise_mu > 0 for ou (a rate, 1/s)")
            self._check_in(self.sigma, "sigma", lambda v: v >= 0,
                           "noise_sigma >= 0 for ou (m/s, the stationary standard deviation)")

    def _check_gauss_markov(self) -> None:
        self._check_in(self.mu, "mu", lambda v: 0 <= v <= 1,
                       "0 <= noise_mu <= 1 for gauss_markov (UUV Simulator's range)")
        self._check_in(self.amp, "amp", lambda v: v >= 0, "noise_amp >= 0 for gauss_markov (m/s)")
        for k in range(3):
            low, high = self.low[k], self.high[k]
            where = "" if len(set(zip(self.low, self.high))) == 1 else f" ({COMPONENTS[k]})"
            if not low < high:
                raise ConfigError(f"noise_min {low!r} is not below noise_max {high!r}{where}: "
                                  f"gauss_markov needs noise_min < noise_max")
            if not low <= 0.0 <= high:
                raise ConfigError(f"noise_min {low!r} and noise_max {high!r}{where} do not hold "
                                  f"0, where the process starts: give noise_min <= 0 <= "
                                  f"noise_max")

    def _check_in(self, values: Triple, name: str, good: Callable[[float], bool],
                  rule: str) -> None:
        for k, v in enumerate(values):
            if not good(v):
                raise ConfigError(f"{PARAMETERS[name]} {v!r}{_where(values, k)} is out of "
                                  f"range: {rule}")

    def _values(self, name: str) -> Triple:
        values: Triple = getattr(self, name)
        return values

    def describe(self) -> dict[str, object]:
        """The model and the parameters it uses, by the node's parameter names (for the
        node's status): ``{"perturbation": "ou", "noise_seed": 7, "noise_mu": [...], ...}``."""
        used = {"none": (), "gauss_markov": ("amp", "mu", "low", "high"),
                "ou": ("mu", "sigma")}[self.model]
        out: dict[str, object] = {"perturbation": self.model}
        if used:
            out["noise_seed"] = self.seed
        out.update({PARAMETERS[name]: list(self._values(name)) for name in used})
        return out


def _where(values: Triple, k: int) -> str:
    """`` (north)`` when the components differ, nothing when one value is shared."""
    return "" if len({repr(v) for v in values}) == 1 else f" ({COMPONENTS[k]})"


def vehicle_key(vehicle: str) -> int:
    """A stable 64-bit hash of a vehicle's name (the first 8 bytes of the SHA-256 of its UTF-8,
    little-endian), the same in every process (Python's ``hash()`` of a str is not)."""
    return int.from_bytes(hashlib.sha256(vehicle.encode("utf-8")).digest()[:8], "little")


def vehicle_stream(seed: int, vehicle: str) -> np.random.Generator:
    """The random stream of one vehicle:
    ``Generator(PCG64(SeedSequence([seed, vehicle_key(vehicle)])))``."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(
        [seed, vehicle_key(vehicle)])))


class Perturbation:
    """One vehicle's three independent processes (east, north, up), advanced by stamps.

    ``at(stamp_s)`` advances to the stamp (seconds, finite) and returns the offset
    ``(east, north, up)`` in m/s: 0 at the first stamp; one step per call with the time since
    the previous call, as UUV Simulator's ``Update(_time)`` does; a step of zero returns the same
    value and draws nothing (UUV would draw and add noise again); a stamp earlier than the last
    (a simulation reset) starts the process over, at 0 at that stamp, with its stream from the
    start as a new ``Perturbation`` would (so a reset run repeats the first one's noise), and
    counts it in ``resets`` for the node to say so once. One caller at a time (not locked): the
    node advances a vehicle's perturbation from the thread that answers its poses, and replaces
    the object whole when the settings change."""

    def __init__(self, settings: PerturbationSettings, vehicle: str) -> None:
        settings.check()
        self.settings = settings
        self.vehicle = vehicle
        self.resets = 0
        self._none = settings.model == "none"
        self._ou = settings.model == "ou"
        self._x: Triple = ZERO
        self._last: float | None = None
        self._start_stream()
        self._ou_params = tuple(zip(settings.mu, settings.sigma))
        self._gm_params = tuple(zip(settings.mu, settings.amp, settings.low, settings.high))

    def reset(self) -> None:
        """Start over (as a new ``Perturbation``): 0 at the next stamp, the stream from its
        start; not counted in ``resets`` (the caller knows why it resets)."""
        self._start_stream()
        self._x = ZERO
        self._last = None

    def _start_stream(self) -> None:
        self._rng = vehicle_stream(self.settings.seed, self.vehicle)
        self._draws: list[list[float]] = []
        self._next = 0

    def _draw(self) -> list[float]:
        """The next step's three numbers (east, north, up). Drawn BLOCK steps at a time: numpy
        fills an array in order from the same stream, so the k-th triple is the one that k
        calls of ``random(3)`` (``standard_normal(3)``) would give."""
        if self._next == len(self._draws):
            block = self._rng.standard_normal((BLOCK, 3)) if self._ou \
                else self._rng.random((BLOCK, 3))
            self._draws = block.tolist()
            self._next = 0
        self._next += 1
        return self._draws[self._next - 1]

    def at(self, stamp_s: float) -> Triple:
        """The offset (east, north, up) in m/s at ``stamp_s`` (seconds), advancing the
        processes to it; an ``InvalidQueryError`` for a stamp that is not finite."""
        if not math.isfinite(stamp_s):
            raise InvalidQueryError(f"stamp {stamp_s!r} s is not finite: a perturbation is "
                                    f"advanced by finite stamps in seconds")
        if self._none:
            return ZERO
        last = self._last
        if last is None or stamp_s < last:
            if last is not None:
                self.reset()
                self.resets += 1
            self._last = stamp_s
            return self._x
        dt = stamp_s - last
        if dt == 0.0:
            return self._x
        self._last = stamp_s
        self._x = self._ou_step(dt) if self._ou else self._gauss_markov_step(dt)
        return self._x

    def _gauss_markov_step(self, dt: float) -> Triple:
        # As GaussMarkovProcess::Update(_time) of UUV Simulator (uuvsimulator/uuv_simulator,
        # uuv_world_plugins/uuv_world_plugins/src/GaussMarkovProcess.cc) and of DAVE
        # (IOES-Lab/dave, gazebo/dave_gz_world_plugins/src/gauss_markov_process.cc), read for
        # issue 21: step = time - last update; var <- (1 - step * mu) * var + noiseAmp *
        # (uniform - 0.5); var clamped to max when >= max, then to min when <= min; last update
        # <- time. One step per call, with the time since the previous call; at the start var is
        # the mean (0 here) and the last update the time then (UnderwaterCurrentPlugin::Load).
        # Their uniform is rand() / RAND_MAX, on [0, 1] in steps of 1/RAND_MAX; numpy's random()
        # is on [0, 1) in steps of 2**-53. They also draw on a step of 0; we do not (see at()).
        u = self._draw()
        out = []
        for x, (mu, amp, low, high), r in zip(self._x, self._gm_params, u):
            x = (1.0 - dt * mu) * x + amp * (r - 0.5)
            if x >= high:
                x = high
            if x <= low:
                x = low
            out.append(x)
        return (out[0], out[1], out[2])

    def _ou_step(self, dt: float) -> Triple:
        # Exact for any step: x(t + dt) | x(t) ~ N(a x(t), sigma^2 (1 - a^2)), a = exp(-mu dt);
        # 1 - a^2 as -expm1(-2 mu dt), exact also for a tiny step.
        n = self._draw()
        out = []
        for x, (mu, sigma), z in zip(self._x, self._ou_params, n):
            out.append(math.exp(-mu * dt) * x + sigma * math.sqrt(-math.expm1(-2.0 * mu * dt)) * z)
        return (out[0], out[1], out[2])

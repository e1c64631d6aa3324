"""What a Monte Carlo sweep varies, and the draw of each run.

A sweep runs one controller, built on the **nominal** parameters, against N rigs that each
differ from them:

- every uncertain plant constant (``Jp .. m``, :func:`controllers.parameters.uncertain_fields`)
  scaled by its own factor drawn uniformly from ``[1 - perturb, 1 + perturb]``;
- the backlash ``kappa``, ``B1`` and ``B2`` scaled likewise within ``± backlash_spread``;
- the initial pitch and yaw drawn uniformly within ``± initial_spread`` rad (at rest);
- encoder noise: white Gaussian noise of standard deviation ``noise`` rad on the measured
  angles (the rates the rig reports are left as they are).

Run ``i`` of a sweep with seed ``s`` draws from its own stream, seeded by
``SeedSequence(s, spawn_key=(i,))`` (the ``i``-th child of ``SeedSequence(s).spawn``), so a
run's draw depends on ``(s, i)`` only: not on N, the batch it lands in, the backend or the
number of workers.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controllers.parameters import uncertain_fields
from twin.plant.params import HeliParams, load_params

__all__ = ["SweepSpec", "RunSample", "BACKLASH_FIELDS", "sample_run", "run_seed",
           "NoiseStream", "NOISE_BLOCK"]

#: Backlash parameters of eq. (1) spread by ``backlash_spread``.
BACKLASH_FIELDS = ("kappa", "B1", "B2")
#: Noise samples drawn per call from a run's noise stream (the batched and the single-rig
#: paths draw the same blocks, so they see the same noise).
NOISE_BLOCK = 1000


@dataclass(frozen=True)
class SweepSpec:
    """Everything that fixes a sweep's table (JSON-ready; stored in its output folder).

    Attributes
    ----------
    controller
        Registry name of the law.
    params
        Nominal parameters: preset name or TOML path (the controller's model).
    perturb
        Relative half-width of the plant-constant spread, 1.
    backlash_spread
        Relative half-width of the kappa, B1, B2 spread, 1.
    initial_spread
        Half-width of the initial pitch and yaw, rad.
    noise
        Standard deviation of the encoder-angle noise, rad.
    n
        Number of runs.
    duration
        Length of each run, s.
    seed
        Sweep seed (the controller's generator is ``default_rng(seed)``, as in ``simulate``).
    reference
        Reference name (``controllers.REFERENCE_NAMES``).
    gains
        Controller keywords (JSON values).
    batch_size
        Runs per batch of the batch engine; fixed per sweep so that every backend runs the
        same batches. The default, 1024, shares the batched loop's per-step Python and numpy
        work among more rigs (docs/benchmarks.md (c): 256 ran at about two thirds of
        1024's rig-steps per CPU second).
    """

    controller: str
    params: str = "paper"
    perturb: float = 0.2
    backlash_spread: float = 0.0
    initial_spread: float = 0.0
    noise: float = 0.0
    n: int = 1000
    duration: float = 25.0
    seed: int = 0
    reference: str = "paper"
    gains: dict[str, Any] = field(default_factory=dict)
    batch_size: int = 1024

    def __post_init__(self) -> None:
        for name in ("perturb", "backlash_spread"):
            v = getattr(self, name)
            if not 0.0 <= v < 1.0:
                raise ValueError(f"--{name.replace('_', '-')} must be in [0, 1), got {v!r}")
        for name in ("initial_spread", "noise"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise ValueError(f"--{name.replace('_', '-')} must be a finite angle >= 0 rad, "
                                 f"got {v!r}")
        if int(self.n) < 1:
            raise ValueError(f"--n (runs) must be >= 1, got {self.n}")
        if int(self.batch_size) < 1:
            raise ValueError(f"--batch-size must be >= 1, got {self.batch_size}")
        if int(self.seed) < 0:
            raise ValueError(f"--seed must be >= 0 (a numpy SeedSequence entropy), got "
                             f"{self.seed}")
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"--duration must be > 0 s, got {self.duration!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping of every field."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SweepSpec:
        """Inverse of :meth:`to_dict` (unknown keys raise ``TypeError``)."""
        return cls(**data)

    def nominal(self) -> HeliParams:
        """The nominal parameter set."""
        return load_params(self.params)

    def batches(self) -> list[range]:
        """Run indices of every batch, in order."""
        b = int(self.batch_size)
        return [range(i, min(i + b, self.n)) for i in range(0, self.n, b)]


@dataclass(frozen=True)
class RunSample:
    """One run's draw.

    Attributes
    ----------
    index
        Run index in the sweep.
    seed
        The run's own seed (derived from the sweep seed and the index).
    params
        The rig's parameters (a perturbed copy of the nominal set).
    factors
        The relative factor of every spread parameter, ``name -> value / nominal``.
    initial_state
        [theta, psi, theta_dot, psi_dot] at the start, rad and rad/s.
    noise
        Encoder-angle noise standard deviation, rad.
    """

    index: int
    seed: int
    params: HeliParams
    factors: dict[str, float]
    initial_state: np.ndarray
    noise: float

    def noise_stream(self) -> NoiseStream:
        """This run's encoder noise, from its own generator."""
        return NoiseStream(self.seed, self.noise)


def run_seed(seed: int, index: int) -> int:
    """The seed of run ``index`` of a sweep seeded ``seed`` (a 63-bit integer)."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(int(index),))
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def sample_run(spec: SweepSpec, index: int, nominal: HeliParams | None = None) -> RunSample:
    """Draw run ``index`` of ``spec`` (see the module docstring).

    Raises
    ------
    twin.plant.params.ParameterError
        The drawn parameters break a rule (e.g. a spread that flips a sign).
    """
    nominal = spec.nominal() if nominal is None else nominal
    seed = run_seed(spec.seed, index)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    names = uncertain_fields(type(nominal))
    f_plant = rng.uniform(1.0 - spec.perturb, 1.0 + spec.perturb, size=len(names))
    f_gear = rng.uniform(1.0 - spec.backlash_spread, 1.0 + spec.backlash_spread,
                         size=len(BACKLASH_FIELDS))
    angles = rng.uniform(-spec.initial_spread, spec.initial_spread, size=2)
    factors = {n: float(f) for n, f in zip(names, f_plant, strict=True)}
    factors.update({n: float(f) for n, f in zip(BACKLASH_FIELDS, f_gear, strict=True)})
    changes = {n: getattr(nominal, n) * f for n, f in factors.items()}
    params = nominal.replace(name=f"{nominal.name}~run{index}", **changes)
    x0 = np.array([angles[0], angles[1], 0.0, 0.0])
    return RunSample(index, seed, params, factors, x0, float(spec.noise))


class NoiseStream:
    """White Gaussian encoder-angle noise of one run, drawn in blocks of :data:`NOISE_BLOCK`.

    Parameters
    ----------
    seed
        The run's seed (the stream is the second child of ``SeedSequence(seed)``).
    std
        Standard deviation, rad (0: no noise, nothing drawn).
    """

    def __init__(self, seed: int, std: float) -> None:
        self.std = float(std)
        self._rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(2)[1])
        self._block = np.zeros((0, 2))
        self._k = 0

    def block(self) -> np.ndarray:
        """The next (NOISE_BLOCK, 2) samples [pitch, yaw], rad."""
        return self._rng.normal(0.0, self.std, size=(NOISE_BLOCK, 2))

    def next(self) -> np.ndarray:
        """The next sample [pitch, yaw], rad (zeros without noise)."""
        if self.std == 0.0:
            return np.zeros(2)
        if self._k == len(self._block):
            self._block, self._k = self.block(), 0
        self._k += 1
        return self._block[self._k - 1]

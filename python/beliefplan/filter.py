"""The particle filter and the simulated true system, over the Rust core."""

from __future__ import annotations

import numpy as np

from . import _core
from .belief import ParticleBelief, _as_float_array
from .scenario import Scenario, load_scenario


def _seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**64:
        raise ValueError(f"seed must be an integer in [0, 2**64), got {seed!r}")
    return int(seed)


__all__ = ["ParticleFilter", "TrueSystem"]


class ParticleFilter:
    """Bootstrap particle filter for a scenario's models; updates a
    :class:`ParticleBelief` in place.

    Parameters
    ----------
    scenario : Scenario or str
    seed : int
        Seeds the process-noise draws and the resampling (same seed, same result,
        with any number of threads).
    ess_threshold : float in (0, 1]
        Resample when ESS / N falls below it (1: every step).
    scheme : ``"systematic"`` (default), ``"stratified"``, ``"residual"``, ``"multinomial"``
    roughening : float >= 0
        After resampling, jitter each axis with std ``roughening * spread * N^(-1/d)``.

    A particle set that gives an observation zero likelihood everywhere raises
    ``ValueError`` ("particle depletion") and is left unchanged.
    """

    def __init__(
        self,
        scenario: Scenario | str,
        seed: int = 0,
        *,
        ess_threshold: float = 0.5,
        scheme: str = "systematic",
        roughening: float = 0.0,
    ):
        sc = load_scenario(scenario)
        self.scenario = sc
        self._core = _core.ParticleFilter(
            sc.dynamics, sc.sensor, _seed(seed), float(ess_threshold), scheme, float(roughening)
        )

    @staticmethod
    def _belief(belief) -> ParticleBelief:
        if not isinstance(belief, ParticleBelief):
            raise ValueError(f"belief must be a beliefplan.ParticleBelief, got {type(belief).__name__}")
        return belief

    def predict(self, belief: ParticleBelief, u) -> None:
        """x_i <- f(x_i, u, w_i) with sampled process noise."""
        self._core.predict(self._belief(belief)._core, _as_float_array("u", u, 1))

    def update(self, belief: ParticleBelief, z) -> dict:
        """Weights by the likelihood of ``z``; resamples when ESS / N < ess_threshold.
        Returns ``{"ess_fraction", "resampled", "log_evidence"}``."""
        return dict(self._core.update(self._belief(belief)._core, _as_float_array("z", z, 1)))

    def step(self, belief: ParticleBelief, u, z) -> dict:
        """``predict(u)`` then ``update(z)``; on error the belief is unchanged."""
        return dict(self._core.step(self._belief(belief)._core, _as_float_array("u", u, 1), _as_float_array("z", z, 1)))


class TrueSystem:
    """The simulated robot: a hidden state stepped with process noise and
    observed with the sensor's state-dependent noise."""

    def __init__(self, scenario: Scenario | str, seed: int = 0, state=None):
        sc = load_scenario(scenario)
        self.scenario = sc
        if state is None:
            self._core = _core.TrueSystem.sample_from(sc.dynamics, sc.sensor, sc.initial_mixture, _seed(seed))
        else:
            self._core = _core.TrueSystem(sc.dynamics, sc.sensor, _as_float_array("state", state, 1), _seed(seed))

    @property
    def state(self) -> np.ndarray:
        return self._core.state

    def step(self, u) -> np.ndarray:
        """Applies ``u`` with sampled process noise; returns the new state."""
        return self._core.step(_as_float_array("u", u, 1))

    def observe(self) -> np.ndarray:
        """An observation of the current state."""
        return self._core.observe()

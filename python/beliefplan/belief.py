"""Particle beliefs: a NumPy front on the Rust ``ParticleBelief``."""

from __future__ import annotations

import numpy as np

from . import _core

__all__ = ["ParticleBelief"]


def _as_float_array(name: str, value, ndim: int) -> np.ndarray:
    if value is None:
        raise ValueError(f"{name} must be an array, got None")
    if np.iscomplexobj(value):
        raise ValueError(f"{name} must be real, got complex values")
    try:
        a = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric, got {type(value).__name__}") from None
    if a.ndim != ndim:
        shape = "(N, n_x)" if ndim == 2 else "(N,)"
        raise ValueError(f"{name} must have shape {shape}, got an array of shape {a.shape}")
    return a


class ParticleBelief:
    """N weighted particles ``b(x) = sum_i w_i delta(x - x_i)``.

    Parameters
    ----------
    particles : array_like, shape (N, n_x)
        The particle states.
    weights : array_like, shape (N,), optional
        Non-negative importance weights, not all zero (normalised here).
        Equal weights when omitted.
    log_weights : array_like, shape (N,), optional
        Log-weights instead of ``weights`` (any offset; ``-inf`` is zero weight).

    Weights are kept as normalised log-weights in the Rust core, so repeated
    Bayesian updates never underflow.
    """

    __slots__ = ("_core",)

    def __init__(self, particles, weights=None, *, log_weights=None):
        p = _as_float_array("particles", particles, 2)
        w = None if weights is None else _as_float_array("weights", weights, 1)
        lw = None if log_weights is None else _as_float_array("log_weights", log_weights, 1)
        self._core = _core.ParticleBelief(p, w, lw)

    @classmethod
    def _wrap(cls, core: _core.ParticleBelief) -> ParticleBelief:
        obj = cls.__new__(cls)
        obj._core = core
        return obj

    def __reduce__(self):
        # Pickled (and copied) exactly: the particles, the normalised
        # log-weights and their weights, bit for bit.
        c = self._core
        return (_restore, (c.particles, c.log_weights, c.weights))

    def __copy__(self) -> ParticleBelief:
        return _restore(self._core.particles, self._core.log_weights, self._core.weights)

    def __deepcopy__(self, memo) -> ParticleBelief:
        return self.__copy__()

    @property
    def particles(self) -> np.ndarray:
        """(N, n_x) particle states: a read-only copy (writing into it raises;
        build a new belief from a changed copy, ``belief.particles.copy()``)."""
        return _read_only(self._core.particles)

    @property
    def weights(self) -> np.ndarray:
        """(N,) normalised weights (a read-only copy)."""
        return _read_only(self._core.weights)

    @property
    def log_weights(self) -> np.ndarray:
        """(N,) normalised log-weights, log-sum-exp 0 (a read-only copy)."""
        return _read_only(self._core.log_weights)

    @property
    def n_particles(self) -> int:
        return self._core.n_particles

    @property
    def dim(self) -> int:
        return self._core.dim

    def __len__(self) -> int:
        return self._core.n_particles

    def mean(self) -> np.ndarray:
        """Weighted mean (not the MAP: for a multimodal belief it may lie between the modes)."""
        return self._core.mean()

    def covariance(self) -> np.ndarray:
        """Weighted covariance about the mean."""
        return self._core.covariance()

    def scatter_about(self, point, angles=()) -> np.ndarray:
        """``sum_i w_i (x_i - p)(x_i - p)^T``: how the particles enter the planner's cost.
        The differences of the components ``angles`` (a heading) are taken on the circle."""
        return self._core.scatter_about(_as_float_array("point", point, 1), _indices("angles", angles))

    def effective_sample_size(self) -> float:
        """``1 / sum_i w_i^2``."""
        return self._core.effective_sample_size()

    def map_estimate(self, grid: bool = True, angles=()) -> np.ndarray:
        """The MAP estimate: the mode of a kernel density estimate (O(N), deterministic,
        independent of the particles' order).

        ``grid=True`` (the default, and what the planner uses; 1- to 3-D
        beliefs): the mode of a binned Gaussian KDE over all particles, whose
        error keeps falling with N, at the cost of one streaming pass.
        ``grid=False``: the sampled estimator (an Epanechnikov KDE on a
        2048-particle subsample, refined by mean-shift), which 4-D and larger
        beliefs always use (``benches/map_accuracy.py`` compares the two).

        ``angles``: the components that are angles (a heading, in (-pi, pi]);
        their MAP is a mode on the circle, so a belief straddling pi gets a
        MAP near pi, not an average near 0 (``Scenario.angles`` gives them)."""
        return self._core.map_estimate(bool(grid), _indices("angles", angles))

    def goal_probability(self, goal, radius: float, indices=None, angles=()) -> float:
        """``P(b, r, x_goal)``: the belief mass strictly within ``radius`` of ``goal``,
        measured over the components ``indices`` (all when None; a goal on the
        position of a unicycle: ``[0, 1]``), the differences of ``angles`` on the circle."""
        ix = None if indices is None else _indices("indices", indices)
        return self._core.goal_probability(
            _as_float_array("goal", goal, 1), float(radius), ix, _indices("angles", angles)
        )

    def __repr__(self) -> str:
        m = self.map_estimate()
        return (
            f"ParticleBelief(n_particles={self.n_particles}, dim={self.dim}, "
            f"map={np.array2string(m, precision=4)}, ess={self.effective_sample_size():.1f})"
        )


def _indices(name: str, value) -> list[int]:
    """State indices as a list of non-negative ints (a clear error otherwise)."""
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ValueError(f"{name} must be non-negative state indices, got {list(value)!r}")
        out.append(int(v))
    return out


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _restore(particles: np.ndarray, log_weights: np.ndarray, weights: np.ndarray) -> ParticleBelief:
    """A belief rebuilt exactly from its parts (``ParticleBelief.__reduce__``)."""
    return ParticleBelief._wrap(_core.ParticleBelief._restore(particles, log_weights, weights))

"""The particle filter's settings (``[filter]`` in a scenario file, ``filter=`` of
:func:`beliefplan.run`), checked when made."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["RESAMPLING_SCHEMES", "FilterConfig"]

#: The resampling schemes the filter offers.
RESAMPLING_SCHEMES = ("systematic", "stratified", "residual", "multinomial")


@dataclass(frozen=True)
class FilterConfig:
    """Particle-filter settings: resample when ESS / N < ``ess_threshold``
    (in (0, 1]; 1 resamples every step) with ``scheme`` (systematic,
    stratified, residual, multinomial); ``roughening`` >= 0 jitters
    resampled particles (0: none). A bad value raises ``ValueError`` naming it."""

    ess_threshold: float = 0.5
    scheme: str = "systematic"
    roughening: float = 0.0

    def __post_init__(self):
        for key in ("ess_threshold", "roughening"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"filter {key} must be a finite number, got {v!r}")
            object.__setattr__(self, key, float(v))
        if not 0.0 < self.ess_threshold <= 1.0:
            raise ValueError(f"filter ess_threshold must be in (0, 1], got {self.ess_threshold}")
        if self.roughening < 0.0:
            raise ValueError(f"filter roughening must be >= 0, got {self.roughening}")
        if self.scheme not in RESAMPLING_SCHEMES:
            raise ValueError(f"filter scheme must be one of {', '.join(RESAMPLING_SCHEMES)}, got {self.scheme!r}")

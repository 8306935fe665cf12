"""GECO (Rezende & Viola 2018, "Taming VAEs"): a reconstruction constraint with a Lagrange
multiplier.

Per step, with ``mse`` the batch's reconstruction MSE (per pixel, mean over the maps) and the
tolerance ``kappa`` (an MSE level)::

    C      = mse - kappa                         constraint, <= 0 when satisfied
    C_ma   = alpha * C_ma + (1 - alpha) * C      moving average (alpha = 0.99; C_ma = C at step 1)
    loss   = KL + lambda * n_pixels * C          (KL summed over the 32 latent dims, nats)
    lambda = clip(lambda * exp(speed * C_ma / kappa), lambda_min, lambda_max)
                                                 (multiplicative update)

so lambda grows while the reconstruction is worse than ``kappa`` and shrinks once it is better:
early in training the reconstruction dominates (no posterior collapse), later the KL pulls the
posterior towards N(0, I) as far as the constraint allows.  ``n_pixels * mse`` is the summed
squared error, so lambda = 1 is the plain Gaussian-likelihood ELBO with variance 1/2 per pixel;
the update is normalised by ``kappa`` so ``speed`` is unit-free.  The update uses the moving
average, which is detached from the graph (lambda gets no gradient).  Under DDP the caller passes
the all-reduced ``mse`` so every rank updates lambda identically.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass


@dataclass
class GECO:
    kappa: float
    alpha: float = 0.99
    speed: float = 0.01
    lam: float = 1.0
    lam_min: float = 1e-3
    lam_max: float = 1e4
    c_ma: float | None = None

    def __post_init__(self) -> None:
        if not (self.kappa > 0 and math.isfinite(self.kappa)):
            raise ValueError(f"GECO kappa must be a positive finite MSE, got {self.kappa!r}")
        if not 0 <= self.alpha < 1:
            raise ValueError(f"GECO alpha must be in [0, 1), got {self.alpha!r}")
        if not 0 < self.lam_min <= self.lam <= self.lam_max:
            raise ValueError("GECO needs 0 < lam_min <= lam <= lam_max")

    def loss(self, kl, mse, n_pixels: int):
        """Differentiable loss for this step (uses the current lambda)."""
        return kl + self.lam * n_pixels * (mse - self.kappa)

    def update(self, mse: float) -> float:
        """Update the moving average and lambda from this step's (detached) MSE; returns lambda."""
        c = float(mse) - self.kappa
        self.c_ma = c if self.c_ma is None else self.alpha * self.c_ma + (1 - self.alpha) * c
        step = max(-50.0, min(50.0, self.speed * self.c_ma / self.kappa))
        self.lam = min(self.lam_max, max(self.lam_min, self.lam * math.exp(step)))
        return self.lam

    def state_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_state(cls, state: dict) -> GECO:
        return cls(**state)

"""Independent numpy references for the GP predictive tests (no bayes_gpdm code)."""

import numpy as np


def circle(n, noise, seed):
    """A noisy closed curve in 3-D: ``n + 1`` points of one turn (the first and last coincide)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n + 1)
    Z = np.stack([np.cos(t), np.sin(t), 0.3 * np.cos(2 * t)], axis=1)
    return Z + noise * rng.standard_normal(Z.shape)


def np_kernel(theta, A, B):
    """GPDM kernel in numpy (RBF + linear), no noise: an independent implementation."""
    a, ell, lin = (
        np.exp(theta[k]) for k in ("log_rbf_variance", "log_lengthscale", "log_linear_variance")
    )
    d2 = ((A[:, None, :] - B[None, :, :]) ** 2).sum(-1)
    return a * np.exp(-0.5 * d2 / ell**2) + lin * A @ B.T

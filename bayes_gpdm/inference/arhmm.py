"""A known baseline for the learned states: a Gaussian autoregressive HMM fitted by EM (dynamax).

The model, for the latent trajectory ``z_1 .. z_T`` of one segment and a hidden state
``s_t ∈ {0 .. K-1}`` per transition ``z_t -> z_{t+1}``::

    s_1 ~ π,   s_{t+1} | s_t ~ P[s_t],
    z_{t+1} | z_t, s_t ~ N(A_{s_t} z_t + b_{s_t}, Σ_{s_t}),

which is :class:`dynamax.hidden_markov_model.LinearAutoregressiveHMM` with one lag, its
*emissions* the targets ``z_{2..T}`` and its *inputs* the sources ``z_{1..T-1}`` (so nothing is
padded: the first frame of a segment is conditioned on, as the GP models condition on it).
Forward filtering, the two-filter smoother, Viterbi and the E-step are dynamax's; the EM loop is
here only because dynamax's ``fit_em`` wants segments of one length (the sufficient statistics
of segments of any lengths are stacked and the library's M-step sums them).

Priors (the fit is MAP, which EM maximises):

* ``π`` and every row of ``P``: dynamax's Dirichlet, concentration ``1.1`` on every entry and
  ``stickiness`` (``κ``) more on staying, ``P[k] ~ Dir(1.1 + κ e_k)``, as the learned-states
  sampler's sticky prior.
* Emissions: a conjugate matrix-normal inverse-Wishart prior per state centred on the pooled
  (one-state) AR fit of the data, worth ``prior_weight`` pseudo-transitions (default ``d + 2``)::

      Σ_k ~ IW(ν₀, Ψ₀),  ν₀ = n₀,  Ψ₀ = (ν₀ + d + 1) Σ̂,
      [A_k b_k] | Σ_k ~ MN(M̂, Σ_k, Λ₀⁻¹),  Λ₀ = n₀ S̄,

  with ``M̂``, ``Σ̂`` the pooled least-squares fit and ``S̄`` the mean of ``x̃ x̃ᵀ``, ``x̃ = [z_t; 1]``
  (a g-prior: ``n₀`` transitions like the data's). Without it a state with fewer transitions than
  ``d + 1`` regressors has no maximum (``Σ_k`` collapses): the bundled walk has 39 transitions
  in ``d = 8``. The M-step is the joint posterior mode: ``Λ = S_xx + Λ₀``,
  ``M = (S_yx + M̂ Λ₀) Λ⁻¹``, ``Σ = (Ψ₀ + S_yy + M̂ Λ₀ M̂ᵀ - M Λ Mᵀ) / (ν₀ + N + d + 1 + d + 1)``.
* ``covariance="diagonal"``: ``Σ_k`` diagonal, each ``σ²_kj ~ IG(ν₀/2, Ψ₀_jj/2)``,
  ``Ψ₀ = (ν₀ + 2) diag(Σ̂)`` (the same mode), ``[A_k b_k]`` as above; its M-step keeps the
  diagonal of the scatter, over ``ν₀ + N + 2 + d + 1``. A full ``Σ_k`` fitted to a few dozen
  transitions learns residual correlations that a held-out clip does not share (the walk's
  held-out density falls from about +10 to -60 nats per transition with one state); the GP
  models' noise is one variance shared by the coordinates.

Restarts: each starts from k-means (:func:`scipy.cluster.vq.kmeans2`, its own seed) on the
standardised ``[z_t, z_{t+1} - z_t]``, each cluster's MAP regression and a sticky ``P``
(``0.9`` on the diagonal); the restart of the highest log posterior is kept.

Held-out one-step density (:meth:`ARHMMFit.one_step_log_density`): for a held-out segment,
``ℓ_t = log p(z_{t+1} | z_1 .. z_t) = log Σ_k p(s_t = k | z_1 .. z_t) N(z_{t+1}; A_k z_t + b_k,
Σ_k)``, the forward filter's predicted state probabilities (the first from the stationary
distribution of ``P``: a held-out clip starts anywhere in the motion) times each state's
Gaussian (:func:`~bayes_gpdm.inference.hmm.one_step_log_densities`, as the learned states').
``Σ_t ℓ_t = log p(z_2 .. z_T | z_1)``, the sequential (prequential) score of the clip; the GP
models' one-step density is the same quantity for a model that is Markov in ``z_t``
(``log p(z_{t+1} | z_t)``), on the same transitions, in the same nats over the same latent
coordinates. The AR-HMM uses the clip's past only through its belief over states.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from scipy.cluster.vq import kmeans2
from scipy.special import gammaln

from ..errors import BayesGPDMError
from .hmm import dynamax_hmm, one_step_log_densities

#: The noise covariances :func:`fit_arhmm` fits.
COVARIANCES = ("full", "diagonal")
#: Dirichlet concentration of every entry of ``π`` and ``P`` (dynamax's default).
CONCENTRATION = 1.1


def _segments(segments: Sequence[np.ndarray]) -> list[np.ndarray]:
    segs = [np.asarray(s, dtype=np.float64) for s in segments]
    for i, s in enumerate(segs):
        if s.ndim != 2:
            raise BayesGPDMError(f"segment {i} has shape {s.shape}; expected (num_frames, d)")
    if len({s.shape[1] for s in segs}) > 1:
        raise BayesGPDMError(f"segments differ in latent_dim: {[s.shape for s in segs]}")
    segs = [s for s in segs if s.shape[0] >= 2]
    if not segs:
        raise BayesGPDMError("no transition: every segment needs two frames or more")
    return segs


@dataclass(frozen=True)
class EmissionPrior:
    """The conjugate prior of every state's ``[A b]`` and ``Σ`` (module docstring): ``M0 (d,
    d+1)``, ``Lambda0 (d+1, d+1)``, ``Psi0 (d, d)``, ``nu0``; ``diagonal``: ``Σ`` diagonal, each
    ``σ²_j ~ IG(ν₀/2, Ψ₀_jj/2)`` in place of the inverse Wishart.
    """

    M0: np.ndarray
    Lambda0: np.ndarray
    Psi0: np.ndarray
    nu0: float
    diagonal: bool = False

    @classmethod
    def pooled(
        cls, X: np.ndarray, Y: np.ndarray, weight: float, diagonal: bool = False
    ) -> EmissionPrior:
        """Centred on the one-state least-squares fit of ``Y`` on ``[X 1]`` (the prior mode of
        ``Σ`` its residual covariance, or that covariance's diagonal), worth ``weight``
        pseudo-transitions.
        """
        n, d = X.shape
        X1 = np.hstack([X, np.ones((n, 1))])
        M, *_ = np.linalg.lstsq(X1, Y, rcond=None)
        R = Y - X1 @ M
        Sigma = R.T @ R / n + 1e-9 * np.eye(d) * np.trace(R.T @ R / n) / d
        nu0 = float(weight)
        if diagonal:  # the inverse gamma's mode β / (α + 1) = Ψ₀_jj / (ν₀ + 2)
            Psi0 = (nu0 + 2) * np.diag(np.diag(Sigma))
        else:  # the inverse Wishart's mode Ψ₀ / (ν₀ + d + 1)
            Psi0 = (nu0 + d + 1) * Sigma
        return cls(M.T, weight * X1.T @ X1 / n, Psi0, nu0, diagonal)

    def log_density(self, weights, biases, covs):
        """``Σ_k log p([A_k b_k], Σ_k)`` (jnp; normalised)."""
        d = self.Psi0.shape[0]
        p = self.Lambda0.shape[0]
        nu = self.nu0
        _, logdet_lam = np.linalg.slogdet(self.Lambda0)
        mn_const = -d * p / 2 * np.log(2 * np.pi) + d / 2 * logdet_lam
        M0, L0, Psi0 = jnp.asarray(self.M0), jnp.asarray(self.Lambda0), jnp.asarray(self.Psi0)
        if self.diagonal:
            alpha, beta = nu / 2, np.diag(self.Psi0) / 2
            ig_const = float(np.sum(alpha * np.log(beta) - gammaln(alpha)))

            def cov_prior(S, logdet_s):
                v = jnp.diag(S)
                return ig_const - (alpha + 1) * logdet_s - jnp.sum(jnp.asarray(beta) / v)
        else:
            _, logdet_psi = np.linalg.slogdet(self.Psi0)
            log_mvgamma = d * (d - 1) / 4 * np.log(np.pi) + float(
                np.sum(gammaln((nu - np.arange(d)) / 2))
            )
            iw_const = nu / 2 * logdet_psi - nu * d / 2 * np.log(2.0) - log_mvgamma

            def cov_prior(S, logdet_s):
                return (
                    iw_const
                    - (nu + d + 1) / 2 * logdet_s
                    - 0.5 * jnp.trace(Psi0 @ jnp.linalg.inv(S))
                )

        def one(A, b, S):
            _, logdet_s = jnp.linalg.slogdet(S)
            Si = jnp.linalg.inv(S)
            D = jnp.concatenate([A, b[:, None]], axis=1) - M0
            mn = mn_const - p / 2 * logdet_s - 0.5 * jnp.trace(Si @ D @ L0 @ D.T)
            return cov_prior(S, logdet_s) + mn

        return jnp.sum(jax.vmap(one)(weights, biases, covs))

    def map_estimate(self, stats: dict):
        """The joint posterior mode of one state's ``A, b, Σ`` from its weighted sums (dynamax's
        emission statistics of one state: ``sum_w, sum_x, sum_y, sum_xxT, sum_xyT, sum_yyT``).
        """
        d = self.Psi0.shape[0]
        p = d + 1
        Sxx = jnp.block(
            [
                [stats["sum_xxT"], stats["sum_x"][:, None]],
                [stats["sum_x"][None, :], stats["sum_w"][None, None]],
            ]
        )
        Syx = jnp.vstack([stats["sum_xyT"], stats["sum_y"][None, :]]).T
        M0, L0 = jnp.asarray(self.M0), jnp.asarray(self.Lambda0)
        Lam = Sxx + L0
        M = jnp.linalg.solve(Lam, (Syx + M0 @ L0).T).T
        scatter = jnp.asarray(self.Psi0) + stats["sum_yyT"] + M0 @ L0 @ M0.T - M @ Lam @ M.T
        if self.diagonal:
            Sigma = jnp.diag(jnp.diag(scatter) / (self.nu0 + stats["sum_w"] + 2 + p))
        else:
            Sigma = scatter / (self.nu0 + stats["sum_w"] + d + 1 + p)
            Sigma = 0.5 * (Sigma + Sigma.T)
        return M[:, :-1], M[:, -1], Sigma


def _model(num_states: int, dim: int, stickiness: float, prior: EmissionPrior):
    """The AR-HMM of dynamax with the emission prior's MAP M-step in place of its ML one."""
    LinearAutoregressiveHMM = dynamax_hmm().LinearAutoregressiveHMM  # noqa: N806
    from dynamax.hidden_markov_model.models.arhmm import LinearAutoregressiveHMMEmissions

    class Emissions(LinearAutoregressiveHMMEmissions):
        def log_prior(self, params):
            return prior.log_density(params.weights, params.biases, params.covs)

        def m_step(self, params, props, batch_stats, m_step_state):
            stats = jax.tree_util.tree_map(lambda x: x.sum(0), batch_stats)
            A, b, S = jax.vmap(prior.map_estimate)(stats)
            return params._replace(weights=A, biases=b, covs=S), m_step_state

    model = LinearAutoregressiveHMM(
        num_states,
        dim,
        num_lags=1,
        initial_probs_concentration=CONCENTRATION,
        transition_matrix_concentration=CONCENTRATION,
        transition_matrix_stickiness=stickiness,
    )
    model.emission_component = Emissions(num_states, dim, num_lags=1)
    return model


@dataclass(frozen=True)
class ARHMMFit:
    """A fitted AR-HMM (:func:`fit_arhmm`).

    Attributes:
        initial_probs: ``π (K,)``.
        transition_matrix: ``P (K, K)``.
        weights: ``A (K, d, d)``.
        biases: ``b (K, d)``.
        covariances: ``Σ (K, d, d)``.
        states: the most probable state sequence (Viterbi) of the training transitions,
            concatenated over segments ``(num_transitions,)``.
        log_likelihood: training ``Σ_segments log p(z_2 .. z_T | z_1)`` (nats).
        log_posterior: ``log_likelihood`` plus the log prior (what EM maximised).
        restart_log_posteriors: the final log posterior of every restart.
        iterations: EM iterations of the kept restart.
        converged: whether it stopped on the tolerance.
        stickiness: extra Dirichlet mass on staying (κ).
        prior_weight: the emission prior's weight in pseudo-transitions.
        covariance: ``"full"`` or ``"diagonal"``.
    """

    initial_probs: np.ndarray
    transition_matrix: np.ndarray
    weights: np.ndarray
    biases: np.ndarray
    covariances: np.ndarray
    states: np.ndarray
    log_likelihood: float
    log_posterior: float
    restart_log_posteriors: np.ndarray
    iterations: int
    converged: bool
    stickiness: float
    prior_weight: float
    covariance: str = "full"

    @property
    def num_states(self) -> int:
        return int(self.transition_matrix.shape[0])

    def emission_log_densities(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """``log N(y_t; A_k x_t + b_k, Σ_k)`` of every row and state ``(n, K)`` (numpy)."""
        X, Y = np.asarray(X, dtype=np.float64), np.asarray(Y, dtype=np.float64)
        out = np.empty((X.shape[0], self.num_states))
        d = X.shape[1]
        for k in range(self.num_states):
            R = Y - X @ self.weights[k].T - self.biases[k]
            L = np.linalg.cholesky(self.covariances[k])
            u = np.linalg.solve(L, R.T)
            logdet = 2 * np.sum(np.log(np.diag(L)))
            out[:, k] = -0.5 * (d * np.log(2 * np.pi) + logdet + np.sum(u**2, axis=0))
        return out

    def one_step_log_density(self, segments: Sequence[np.ndarray]) -> dict:
        """Held-out one-step predictive log density (module docstring), each segment its own
        (no transition joins two), the first state of each from the stationary distribution.

        Returns:
            ``{"total", "mean_per_transition", "per_transition" (n,), "num_transitions"}``, the
            keys of :func:`bayes_gpdm.metrics.predictive.one_step_log_density`.
        """
        segs = _segments(segments)
        if segs[0].shape[1] != self.weights.shape[1]:
            raise BayesGPDMError(
                f"held-out latents have d = {segs[0].shape[1]}, the model {self.weights.shape[1]}"
            )
        per = np.concatenate(
            [
                one_step_log_densities(
                    self.emission_log_densities(s[:-1], s[1:]), self.transition_matrix
                )
                for s in segs
            ]
        )
        total = float(per.sum())
        return {
            "total": total,
            "mean_per_transition": total / per.size,
            "per_transition": per,
            "num_transitions": int(per.size),
        }


def _initial_params(model, key, segs, prior, num_states, rng_seed):
    X = np.concatenate([s[:-1] for s in segs])
    Y = np.concatenate([s[1:] for s in segs])
    F = np.hstack([X, Y - X])
    F = (F - F.mean(0)) / (F.std(0) + 1e-12)
    _, lab = kmeans2(F, num_states, minit="++", seed=rng_seed)
    A, b, S = [], [], []
    for k in range(num_states):
        w = (lab == k).astype(np.float64)
        stats = {
            "sum_w": jnp.asarray(w.sum()),
            "sum_x": jnp.asarray(w @ X),
            "sum_y": jnp.asarray(w @ Y),
            "sum_xxT": jnp.asarray((X * w[:, None]).T @ X),
            "sum_xyT": jnp.asarray((X * w[:, None]).T @ Y),
            "sum_yyT": jnp.asarray((Y * w[:, None]).T @ Y),
        }
        a, bb, s = prior.map_estimate(stats)
        A.append(a), b.append(bb), S.append(s)
    P = np.full((num_states, num_states), 0.1 / max(num_states - 1, 1))
    np.fill_diagonal(P, 0.9 if num_states > 1 else 1.0)
    return model.initialize(
        key,
        initial_probs=jnp.full(num_states, 1.0 / num_states),
        transition_matrix=jnp.asarray(P),
        emission_weights=jnp.stack(A),
        emission_biases=jnp.stack(b),
        emission_covariances=jnp.stack(S),
    )


def fit_arhmm(
    segments: Sequence[np.ndarray],
    num_states: int,
    *,
    stickiness: float = 10.0,
    prior_weight: float | None = None,
    num_restarts: int = 8,
    max_iter: int = 300,
    tol: float = 1e-6,
    seed: int = 0,
    covariance: str = "full",
) -> ARHMMFit:
    """Fit a ``K``-state Gaussian AR(1)-HMM by MAP EM with restarts (module docstring).

    Args:
        segments: latent trajectories ``(num_frames_i, d)``, each its own (a cyclic clip
            already closed by its first frame); one-frame segments are skipped.
        num_states: ``K``.
        stickiness: ``κ``, the extra Dirichlet weight on staying in a state.
        prior_weight: the emission prior's pseudo-transitions ``n₀`` (default ``d + 2``).
        num_restarts: k-means starts; the one of the highest log posterior is kept.
        max_iter: most EM iterations per restart.
        tol: stop when the log posterior rises by less than ``tol`` per transition.
        seed: seeds the restarts.
        covariance: ``"full"`` (``Σ_k`` any covariance, an inverse-Wishart prior) or
            ``"diagonal"`` (independent noise per latent coordinate, an inverse-gamma prior on
            each variance), the GP models' noise being one variance shared by the coordinates.
    """
    if covariance not in COVARIANCES:
        raise BayesGPDMError(
            f"covariance must be one of {', '.join(COVARIANCES)}, got {covariance!r}"
        )
    if num_states < 1:
        raise BayesGPDMError(f"num_states must be >= 1, got {num_states}")
    segs = _segments(segments)
    d = segs[0].shape[1]
    X = np.concatenate([s[:-1] for s in segs])
    Y = np.concatenate([s[1:] for s in segs])
    n = X.shape[0]
    weight = float(d + 2 if prior_weight is None else prior_weight)
    if weight <= d - 1:
        raise BayesGPDMError(f"prior_weight must be > d - 1 = {d - 1}, got {weight}")
    prior = EmissionPrior.pooled(X, Y, weight, diagonal=covariance == "diagonal")
    model = _model(num_states, d, stickiness, prior)
    data = [(jnp.asarray(s[1:]), jnp.asarray(s[:-1])) for s in segs]

    def log_prior(params):
        # one state: π = P = 1, no Dirichlet (tfp's needs two entries)
        if num_states == 1:
            e = params.emissions
            return prior.log_density(e.weights, e.biases, e.covs)
        return model.log_prior(params)

    @jax.jit
    def em_step(params, m_state):
        out = [model.e_step(params, y, x) for y, x in data]
        stats = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *[o[0] for o in out])
        ll = sum(o[1] for o in out)
        lp = ll + log_prior(params)
        params, m_state = model.m_step(params, props, stats, m_state)
        return params, m_state, ll, lp

    @jax.jit
    def score(params):
        ll = sum(model.marginal_log_prob(params, y, x) for y, x in data)
        return ll, ll + log_prior(params)

    best = None
    lps = []
    keys = jax.random.split(jax.random.PRNGKey(seed), num_restarts)
    for r in range(num_restarts):
        # k-means' legacy seed must be below 2**32: the modulus keeps every smaller value
        kseed = (seed * 1000 + r) % 2**32
        params, props = _initial_params(model, keys[r], segs, prior, num_states, kseed)
        m_state = model.initialize_m_step_state(params, props)
        last, converged, it = -np.inf, False, 0
        while it < max_iter and not converged:
            params, m_state, _, lp = em_step(params, m_state)
            it += 1
            converged = abs(float(lp) - last) < tol * n
            last = float(lp)
        ll, lp = (float(v) for v in score(params))
        lps.append(lp)
        if np.isfinite(lp) and (best is None or lp > best[0]):
            best = (lp, ll, params, it, converged)
    if best is None:
        raise BayesGPDMError("every AR-HMM restart ended with a non-finite log posterior")
    lp, ll, params, it, converged = best
    states = np.concatenate(
        [np.asarray(model.most_likely_states(params, y, x)) for y, x in data]
    ).astype(np.int64)
    e = params.emissions
    return ARHMMFit(
        initial_probs=np.asarray(params.initial.probs),
        transition_matrix=np.asarray(params.transitions.transition_matrix),
        weights=np.asarray(e.weights),
        biases=np.asarray(e.biases),
        covariances=np.asarray(e.covs),
        states=states,
        log_likelihood=ll,
        log_posterior=lp,
        restart_log_posteriors=np.asarray(lps),
        iterations=int(it),
        converged=bool(converged),
        stickiness=float(stickiness),
        prior_weight=weight,
        covariance=covariance,
    )


__all__ = ["COVARIANCES", "ARHMMFit", "EmissionPrior", "fit_arhmm"]

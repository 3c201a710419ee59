import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.decomposition import PCA

from bayes_gpdm.contacts import contact_effectors
from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.features import encode, feature_kinematics
from bayes_gpdm.kinematics.fk import point_index
from bayes_gpdm.latent import (
    column_scales,
    energy_curve,
    fit_pca,
    foot_error_by_dimension,
    foot_weights,
    project,
    reconstruct,
)


@pytest.fixture(scope="module")
def walk_features(walk):
    return encode(walk)


def test_pca_matches_scikit_learn(walk_features):
    Q = walk_features.values
    ours = fit_pca(Q, 3)
    ref = PCA(n_components=3).fit(Q)
    np.testing.assert_allclose(
        np.asarray(ours.energy)[:3], np.cumsum(ref.explained_variance_ratio_), atol=1e-12
    )
    z = np.asarray(project(ours, jnp.asarray(Q)))
    zr = ref.transform(Q)
    # components are defined up to sign
    for k in range(3):
        s = np.sign(z[:, k] @ zr[:, k])
        np.testing.assert_allclose(z[:, k], s * zr[:, k], atol=1e-10)
    rec = np.asarray(reconstruct(ours, jnp.asarray(z)))
    np.testing.assert_allclose(rec, ref.inverse_transform(zr), atol=1e-10)


def test_full_rank_reconstruction_is_exact(walk_features):
    Q = walk_features.values
    r = np.linalg.matrix_rank(Q - Q.mean(0))
    lm = fit_pca(Q, r)
    np.testing.assert_allclose(
        np.asarray(reconstruct(lm, project(lm, jnp.asarray(Q)))), Q, atol=1e-9
    )


def test_standardized_pca_is_pca_of_z_scores(walk_features):
    Q = walk_features.values
    lm = fit_pca(Q, 2, standardize=True)
    sd = Q.std(0)
    sd[sd < 1e-12] = 1.0
    ref = PCA(n_components=2).fit((Q - Q.mean(0)) / sd)
    np.testing.assert_allclose(
        np.asarray(lm.energy)[:2], np.cumsum(ref.explained_variance_ratio_), atol=1e-12
    )


def test_energy_curve_is_monotone_to_one(walk_features):
    e = energy_curve(walk_features.values)
    assert np.all(np.diff(e) >= -1e-15) and e[-1] == pytest.approx(1.0)


def test_figure1_error_shrinks_with_dimension(walk_features):
    r = foot_error_by_dimension([walk_features], dims=[1, 3, 10, 30])
    assert r["dims"] == [1, 3, 10, 30]
    m = r["mean_cm"]
    assert m[0] > m[1] > m[2] > m[3]
    assert m[3] < 0.1  # 30 components of a 39-frame clip: nearly exact poses
    assert 0.8 < r["energy"][1] < 0.95  # d = 3 on the walk


def test_bad_latent_dim(walk_features):
    with pytest.raises(BayesGPDMError, match="latent_dim"):
        fit_pca(walk_features.values, 0)


def test_explicit_scale_is_pca_of_scaled_columns(walk_features):
    Q = walk_features.values
    c = np.random.default_rng(1).uniform(0.5, 2.0, size=Q.shape[1])
    lm = fit_pca(Q, 3, scale=c)
    ref = PCA(n_components=3).fit((Q - Q.mean(0)) / c)
    np.testing.assert_allclose(
        np.asarray(lm.energy)[:3], np.cumsum(ref.explained_variance_ratio_), atol=1e-12
    )
    with pytest.raises(BayesGPDMError, match="not both"):
        fit_pca(Q, 3, scale=c, standardize=True)
    with pytest.raises(BayesGPDMError, match="positive"):
        fit_pca(Q, 3, scale=np.zeros(Q.shape[1]))


def test_std_scaling_is_standardize(walk, walk_features):
    Q = walk_features.values
    c = column_scales(walk_features, "std")
    a, b = fit_pca(Q, 3, scale=c), fit_pca(Q, 3, standardize=True)
    np.testing.assert_allclose(np.asarray(a.components), np.asarray(b.components), atol=1e-12)
    assert np.all(column_scales(walk_features, "none") == 1.0)
    with pytest.raises(BayesGPDMError, match="unknown feature scaling"):
        column_scales(walk_features, "mad")


def test_foot_weights_are_the_levers_of_the_legs(walk, walk_features):
    f = walk_features
    eff = contact_effectors(walk)
    w = foot_weights(f, eff)
    cols = f.layout.columns
    upper = [c for c in cols if c.split("_")[0] in ("chest", "neck", "right", "left")]
    upper = [c for c in upper if not any(k in c for k in ("hip", "knee", "ankle"))]
    assert upper and all(w[cols.index(c)] == 0.0 for c in upper)  # arms don't move the feet
    assert w[cols.index("root_height")] < 1e-9  # nor does the root's height, in its frame
    # a knee angle moves each foot point of its leg by at most its distance from the knee
    pos = np.asarray(feature_kinematics(f.layout)(f.values, f.origin))
    sk = f.layout.skeleton
    knee = pos[:, point_index(sk, "right_knee")]
    pts = [point_index(sk, e) for e in eff if e.startswith("right")]
    reach = np.sqrt(np.mean(np.sum((pos[:, pts] - knee[:, None]) ** 2, axis=(1, 2))))
    wk = w[cols.index("right_knee_angle")]
    assert 0.5 * reach < wk <= reach * (1 + 1e-3)
    assert w[cols.index("root_velocity_x")] == pytest.approx(f.layout.frame_time)

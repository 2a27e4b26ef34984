"""How the bring-up combines its passes (``characterisation.robust_mean``)."""

import numpy as np

from photonic_mesh.characterisation import robust_mean


def _passes(rng: np.random.Generator, n_passes: int = 3, n_sites: int = 40
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return noisy estimates of a true value per site, with inverse-variance weights."""
    truth = 1 + 0.05 * rng.standard_normal(n_sites)
    weights = rng.uniform(0.2, 5.0, (n_passes, n_sites))
    values = truth + 0.002 * rng.standard_normal((n_passes, n_sites)) / np.sqrt(weights)
    return truth, values, weights


def test_without_outliers_it_is_the_weighted_mean() -> None:
    _, values, weights = _passes(np.random.default_rng(1))
    mean, kept = robust_mean(values, weights, 0.0)
    assert np.allclose(mean, (weights * values).sum(0) / weights.sum(0))
    assert np.allclose(kept, weights.sum(0))


def test_a_pass_gone_wrong_at_one_site_is_dropped() -> None:
    truth, values, weights = _passes(np.random.default_rng(2))
    values[2, 7] = truth[7] * 0.924           # as one bring-up's B2 gain, at normal weight
    mean, kept = robust_mean(values, weights, 0.0)
    assert abs(mean[7] - truth[7]) < 0.005
    assert kept[7] == weights[:2, 7].sum()
    others = np.arange(values.shape[1]) != 7
    assert np.allclose(kept[others], weights[:, others].sum(0))


def test_sites_never_seen_get_the_default() -> None:
    _, values, weights = _passes(np.random.default_rng(3))
    weights[:, 4] = 0.0
    weights[1:, 5] = 0.0                      # seen once: kept as it is
    mean, kept = robust_mean(values, weights, 0.5)
    assert mean[4] == 0.5 and kept[4] == 0.0
    assert mean[5] == values[0, 5] and kept[5] == weights[0, 5]

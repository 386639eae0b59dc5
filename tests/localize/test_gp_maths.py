"""The GP maths and the device-transform estimators against scikit-learn, brute force and
known truths."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from fpkit import gp
from fpkit.localize.calibration import (
    TransformEvidence,
    TransformPrior,
    fit_device_transform,
    loglik_fixed,
    loglik_grid,
    pooled_prior,
    unheard_logprob,
)


# ------------------------------------------------------------------ GP maths
def _data(n=60, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 40, (n, 2))
    y = -65 - 12 * np.sin(x[:, 0] / 8) + 6 * np.cos(x[:, 1] / 5) + rng.normal(0, 2, n)
    return x, y - y.mean()


def test_gp_matches_scikit_learn():
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel
    x, y = _data()
    ell, ratio, ll = gp.fit_per_output(x, y, mean="zero", refine=True)
    g = gp.IndependentGPs(lengthscale=ell, noise_ratio=ratio, mean="zero").fit(x, y)
    sf2 = g.variance_[0]
    kernel = ConstantKernel(50, (1e-3, 1e5)) * Matern(10, (0.5, 500), nu=0.5) \
        + WhiteKernel(5, (1e-6, 1e4))
    sk = GaussianProcessRegressor(kernel, n_restarts_optimizer=4, random_state=0).fit(x, y)
    # same optimum: hyperparameters and log-likelihood
    p = sk.kernel_.get_params()
    assert p["k1__k2__length_scale"] == pytest.approx(ell[0], rel=2e-3)
    assert p["k1__k1__constant_value"] == pytest.approx(sf2, rel=5e-3)
    assert p["k2__noise_level"] == pytest.approx(ratio[0] * sf2, rel=5e-3)
    assert sk.log_marginal_likelihood_value_ == pytest.approx(ll[0], abs=1e-5)
    # at the same hyperparameters: log-likelihood, posterior mean and variance to 1e-6
    theta = np.log([sf2, ell[0], ratio[0] * sf2])
    assert sk.log_marginal_likelihood(theta) == pytest.approx(g.loglik_[0], abs=1e-6)
    fixed = GaussianProcessRegressor(ConstantKernel(sf2, "fixed") * Matern(ell[0], "fixed",
                                                                           nu=0.5)
                                     + WhiteKernel(ratio[0] * sf2, "fixed"),
                                     optimizer=None).fit(x, y)
    xs = np.random.default_rng(5).uniform(0, 40, (25, 2))
    mu, var = g.predict(xs)
    m2, sd = fixed.predict(xs, return_std=True)
    np.testing.assert_allclose(mu[:, 0], m2, rtol=0, atol=1e-6)
    np.testing.assert_allclose(var[:, 0], sd ** 2, rtol=1e-6)


@pytest.mark.parametrize("kernel", ["exponential", "matern52"])
def test_grid_search_is_the_cell_by_cell_profile_likelihood(kernel):
    """fit_per_output merges, measures distances and builds each length scale's correlation
    once: the same likelihoods as profile_loglik in every cell (to rounding: LAPACK's last
    bit can follow an array's memory alignment), hence the same cells."""
    rng = np.random.default_rng(4)
    x = np.repeat(rng.uniform(0, 30, (25, 2)), 2, axis=0)[:45]
    y = rng.normal(-70, 6, (45, 4))
    ells, ratios = (2.0, 7.0, 30.0), (0.01, 0.3, 3.0)
    ell, ratio, top = gp.fit_per_output(x, y, kernel=kernel, lengthscales=ells,
                                        noise_ratios=ratios)
    cells = [(a, b) for a in ells for b in ratios]
    ll = np.array([gp.profile_loglik(x, y, lengthscale=a, noise_ratio=b, kernel=kernel)[0]
                   for a, b in cells])
    best = ll.argmax(axis=0)
    np.testing.assert_allclose(top, ll[best, np.arange(4)], rtol=1e-13, atol=0)
    assert np.array_equal(ell, [cells[b][0] for b in best])
    assert np.array_equal(ratio, [cells[b][1] for b in best])
    assert len(set(best)) > 1            # the columns chose different cells


@pytest.mark.parametrize("kernel", sorted(gp.KERNELS))
def test_repeated_positions_are_merged_exactly(kernel):
    rng = np.random.default_rng(2)
    x = np.repeat(rng.uniform(0, 30, (15, 2)), 4, axis=0)
    y = rng.normal(-70, 6, (60, 3))
    ll, sf2, m, *_ = gp.profile_loglik(x, y, lengthscale=6, noise_ratio=0.4, kernel=kernel)
    from scipy.linalg import cho_factor, cho_solve
    r = gp.correlation_matrix(x, x, lengthscale=6, kernel=kernel) + 0.4 * np.eye(60)
    c = cho_factor(r)
    one = np.ones(60)
    for j in range(3):
        mj = one @ cho_solve(c, y[:, j]) / (one @ cho_solve(c, one))
        e = y[:, j] - mj
        s = e @ cho_solve(c, e) / 60
        full = -0.5 * (60 * np.log(s) + 2 * np.log(np.diag(c[0])).sum() + 60
                       + 60 * np.log(2 * np.pi))
        assert ll[j] == pytest.approx(full, abs=1e-8) and m[j] == pytest.approx(mj)
        assert sf2[j] == pytest.approx(s)


@pytest.mark.slow
def test_calibration_is_the_exact_box_optimum():
    rng = np.random.default_rng(1)
    M, G, T = 10, 25, 5
    mu = rng.uniform(-95, -40, (G, M))
    s2 = rng.uniform(10, 60, (G, M))
    obs = rng.uniform(-100, -30, (T, M))
    obs[0] = 1.15 * mu[3] + 12 + rng.normal(0, 1, M)
    obs[1] = 0.6 * mu[5] - 35                               # optimum on the box boundary
    heard = rng.uniform(size=(T, M)) > 0.3
    heard[:, :3] = True
    obs = np.where(heard, obs, -100.0)
    transform = mu > -80
    ll, a, b = loglik_grid(obs, mu, s2, heard=heard, transform=transform)
    for t in range(T):
        for v in range(G):
            tr = heard[t] & transform[v]
            fixed = 0.5 * np.sum((obs[t, ~tr] - mu[v, ~tr]) ** 2 / s2[v, ~tr]
                                 + np.log(2 * np.pi * s2[v, ~tr]))

            def nll(p):
                return fixed + 0.5 * np.sum((obs[t, tr] - p[0] * mu[v, tr] - p[1]) ** 2
                                            / (p[0] ** 2 * s2[v, tr])
                                            + np.log(2 * np.pi * p[0] ** 2 * s2[v, tr]))
            best = min((minimize(nll, [a0, b0], bounds=[(0.8, 1.2), (-20, 20)])
                        for a0 in (0.8, 1.0, 1.2) for b0 in (-20, 0, 20)), key=lambda r: r.fun)
            assert -best.fun <= ll[t, v] + 1e-8
            assert ll[t, v] == pytest.approx(-nll([a[t, v], b[t, v]]), abs=1e-8)
    assert b[1, 5] == pytest.approx(-20)                      # the optimum on the b bound


def test_censored_likelihood_by_brute_force():
    """Heard APs: the Gaussian of the transformed map; unheard: ln(eps + (1 - eps) Phi)."""
    from scipy.stats import norm
    rng = np.random.default_rng(4)
    M, G, T = 8, 12, 4
    mu = rng.uniform(-98, -40, (G, M))
    s2 = rng.uniform(10, 60, (G, M))
    heard = rng.uniform(size=(T, M)) > 0.4
    obs = np.where(heard, rng.uniform(-95, -35, (T, M)), -100.0)
    transform = mu > -80
    ulp = unheard_logprob(mu, s2, sensitivity_dbm=-97.0, miss_prob=0.1)
    np.testing.assert_allclose(ulp, np.log(0.1 + 0.9 * norm.cdf((-97.0 - mu) / np.sqrt(s2))))
    a = np.array([0.9, 1.0, 1.1, 1.2])
    b = np.array([-5.0, 0.0, 3.0, 12.0])
    ll = loglik_fixed(obs, mu, s2, a=a, b=b, heard=heard, transform=transform,
                      unheard_logp=ulp)
    best, ba, bb = loglik_grid(obs, mu, s2, heard=heard, transform=transform,
                               unheard_logp=ulp)
    for t in range(T):
        for v in range(G):
            tot = 0.0
            for j in range(M):
                if not heard[t, j]:
                    tot += np.log(0.1 + 0.9 * norm.cdf(-97.0, mu[v, j], np.sqrt(s2[v, j])))
                elif transform[v, j]:
                    tot += norm.logpdf(obs[t, j], a[t] * mu[v, j] + b[t],
                                       a[t] * np.sqrt(s2[v, j]))
                else:
                    tot += norm.logpdf(obs[t, j], mu[v, j], np.sqrt(s2[v, j]))
            assert ll[t, v] == pytest.approx(tot, abs=1e-8)
            # the box optimum is at least as good as this (a, b), and is the likelihood there
            assert best[t, v] >= ll[t, v] - 1e-9
            at = loglik_fixed(obs[t:t + 1], mu[v:v + 1], s2[v:v + 1], a=ba[t, v], b=bb[t, v],
                              heard=heard[t:t + 1], transform=transform[v:v + 1],
                              unheard_logp=ulp[v:v + 1])
            assert at[0, 0] == pytest.approx(best[t, v], abs=1e-8)
    # miss_prob bounds what a missing AP can cost
    assert ulp.min() >= np.log(0.1) - 1e-12
    with pytest.raises(ValueError, match="miss_prob"):
        unheard_logprob(mu, s2, miss_prob=0.0)


def _tobit_sample(a, b, tau, n=200, m=10, seed=0):
    """A device reading ``a y + b`` (noise scaled by ``a``) of a map ``N(mu, 25)``: ``n``
    fingerprints, each at its own known point, over ``m`` APs, reporting only readings above
    ``tau``. Returns (posteriors, readings, heard, mu, s2) for :class:`TransformEvidence`."""
    rng = np.random.default_rng(seed)
    mu = rng.uniform(-95, -40, (n, m))
    o = a * (mu + rng.normal(0, 5.0, mu.shape)) + b
    heard = o > tau
    return np.eye(n), np.where(heard, o, 0.0), heard, mu, np.full((n, m), 25.0)


@pytest.mark.parametrize("a,b", [(0.88, -9.0), (1.12, 8.0), (1.0, 0.0)])
def test_device_transform_censored_em_recovers_a_truncated_line(a, b):
    """Readings below the phone's level are lost: least squares on what was heard flattens
    the line (the weak end is read high); the censored model recovers (a, b), and the
    misses alone (no readings' levels) still say which way b lies."""
    post, obs, H, mu, s2 = _tobit_sample(a, b, tau=-88.0)
    ev = TransformEvidence().add(post, obs, H, mu, s2)
    fa, fb, hess, _ = fit_device_transform(ev, tau=-88.0, miss_prob=1e-6, prior=None)
    assert fa == pytest.approx(a, abs=0.04)
    assert fa * -70 + fb == pytest.approx(a * -70 + b, abs=1.0)
    assert np.all(np.linalg.eigvalsh(hess) > 0)                  # a proper optimum
    # the heard readings alone (misses ignored: eps = 1) give the flattened line
    na, nb, *_ = fit_device_transform(ev, tau=-88.0, miss_prob=1.0, prior=None)
    if b < 0:
        assert na < a - 0.04


def test_device_transform_prior_and_pooled_spread():
    """Little evidence stays at the identity, much evidence gets the device's own transform;
    the pooled prior's spread follows the devices' scatter beyond their own noise."""
    post, obs, H, mu, s2 = _tobit_sample(1.1, 6.0, tau=-200.0, n=300)
    few = TransformEvidence().add(post[:1], obs[:1], H[:1], mu, s2)
    many = TransformEvidence().add(post, obs, H, mu, s2)
    tight = TransformPrior(sd_a=0.02, sd_b=1.0)
    a_few, b_few, *_ = fit_device_transform(few, tau=-200.0, prior=tight, temperature=3.0)
    a_many, b_many, *_ = fit_device_transform(many, tau=-200.0, prior=TransformPrior(),
                                             temperature=3.0)
    assert abs(a_few - 1) < 0.03 and abs(b_few) < 1.5
    assert a_many * -70 + b_many == pytest.approx(1.1 * -70 + 6, abs=1.0)
    H0 = np.eye(2) * 1e8                                           # precise estimates
    wide = pooled_prior([(1.2, 10.0, H0), (0.8, -10.0, H0)] * 5, TransformPrior(0.1, 8.0))
    narrow = pooled_prior([(1.0, 0.0, H0)] * 10, TransformPrior(0.1, 8.0))
    assert wide.sd_a > 0.15 and wide.sd_b > 9 and narrow.sd_a < 0.05 and narrow.sd_b < 4
    assert pooled_prior([], TransformPrior(0.1, 8.0)) == TransformPrior(0.1, 8.0)


def test_device_transform_evidence_ignores_aps_nobody_heard():
    """An AP that none of the fingerprints reported is taken as gone, not as evidence that
    the device reads low: its misses add nothing."""
    post = np.full((2, 3), 1 / 3)
    obs = np.array([[-60.0, 0.0], [-62.0, 0.0]])
    H = np.array([[True, False], [True, False]])
    mu = np.array([[-60.0, -50.0]] * 3)
    ev = TransformEvidence().add(post, obs, H, mu, np.full((3, 2), 25.0))
    assert len(ev.cells[0]) == 0
    assert ev.n_readings == pytest.approx(2.0)


def _evidence_floor(rng, G: int, M: int, T: int) -> tuple:
    """A random floor's evidence arguments: posteriors (T, G), readings and heard mask
    (T, M), the map's mu and s2 (G, M)."""
    mu = np.round(rng.uniform(-95, -45, (G, M)))
    s2 = rng.choice([25.0, 36.0, 49.0], (G, M))
    post = rng.dirichlet(np.ones(G), T)
    H = rng.uniform(size=(T, M)) < 0.6
    obs = np.where(H, rng.uniform(-90, -40, (T, M)), 0.0)
    return post, obs, H, mu, s2


def test_device_transform_evidence_of_two_floors_is_the_sum_of_each():
    """Evidence adds up over floors: the misses' bins of two maps merged on one lattice give
    the log-likelihood of the two floors' evidence summed, whatever (a, b, k)."""
    rng = np.random.default_rng(8)
    evs, both = [], TransformEvidence()
    for _ in range(2):
        floor = _evidence_floor(rng, 30, 6, 4)
        evs.append(TransformEvidence().add(*floor))
        both.add(*floor)
    assert len(both.cells[0]) < len(evs[0].cells[0]) + len(evs[1].cells[0])   # bins shared
    for a, b, k in ((1.0, 0.0, 1.0), (0.9, -5.0, 0.7), (1.15, 8.0, 1.6)):
        kw = dict(tau=-88.0, miss_prob=0.05, scale2=k)
        assert both.loglik(a, b, **kw) == pytest.approx(
            sum(e.loglik(a, b, **kw) for e in evs), rel=1e-10)


def test_merged_evidence_is_the_evidence_added_in_one_place_bit_for_bit():
    """An engine unit's evidence of its floors, merged in the driver in the units' order, is
    the evidence added floor after floor in one place: the same sums and bins, bit for bit."""
    rng = np.random.default_rng(9)
    one, merged = TransformEvidence(), TransformEvidence()
    for _ in range(3):
        floor = _evidence_floor(rng, 25, 5, 3)
        one.add(*floor)
        merged.merge(TransformEvidence().add(*floor))
    assert np.array_equal(one.heard, merged.heard)
    assert one.n_fingerprints == merged.n_fingerprints == 9
    for x, y in zip(one.cells, merged.cells):
        assert np.array_equal(x, y)
    assert one.loglik(0.9, -4.0, tau=-90.0, miss_prob=0.05) == \
        merged.loglik(0.9, -4.0, tau=-90.0, miss_prob=0.05)


def test_device_transform_evidence_gradient_is_the_loglik_s():
    """The M step's exact gradient against central differences of the log-likelihood, in
    (a, b, ln k), with and without misses."""
    rng = np.random.default_rng(9)
    G, M, T = 40, 8, 6
    mu = rng.uniform(-95, -45, (G, M))
    s2 = rng.uniform(20, 60, (G, M))
    post = rng.dirichlet(np.ones(G), T)
    H = rng.uniform(size=(T, M)) < 0.6
    obs = np.where(H, rng.uniform(-90, -40, (T, M)), 0.0)
    ev = TransformEvidence().add(post, obs, H, mu, s2)
    for eps in (0.05, 1.0):
        for x in ((1.0, 0.0, 0.0), (0.87, -6.0, -0.4), (1.12, 9.0, 0.5)):
            ll, g = ev.loglik_grad(*x, tau=-88.0, miss_prob=eps)
            assert ll == pytest.approx(ev.loglik(x[0], x[1], tau=-88.0, miss_prob=eps,
                                                 scale2=float(np.exp(x[2]))), rel=1e-12)
            for j, h in enumerate((1e-5, 1e-4, 1e-5)):
                up, down = np.array(x), np.array(x)
                up[j] += h
                down[j] -= h
                num = (ev.loglik_grad(*up, tau=-88.0, miss_prob=eps)[0]
                       - ev.loglik_grad(*down, tau=-88.0, miss_prob=eps)[0]) / (2 * h)
                assert g[j] == pytest.approx(num, rel=1e-5, abs=1e-6), (eps, x, j)


def test_shared_bins_give_each_map_its_own_misses_bit_for_bit():
    """Several maps' bins on one lattice: the misses' table of each map, evaluated once for
    all, is the one the map evaluates itself, to the last bit."""
    from fpkit.localize.calibration import CellBins, DeviceLikelihood, SharedBins
    rng = np.random.default_rng(10)
    liks, bins = [], []
    for _ in range(3):
        G, M, T = 25, 5, 3
        mu = np.round(rng.uniform(-100, -40, (G, M)), 1)
        s2 = rng.choice([25.0, 36.0, 49.0, 57.3], (G, M))
        H = rng.uniform(size=(T, M)) < 0.5
        obs = np.where(H, rng.uniform(-90, -40, (T, M)), 0.0)
        bins.append(CellBins(mu, s2))
        liks.append(DeviceLikelihood(obs, H, mu, s2, bins=bins[-1]))
    shared = SharedBins(bins)
    assert len(shared.mu) < sum(len(b) for b in bins)
    for a, b, k in ((1.0, 0.0, 1.0), (0.91, -7.5, 0.6)):
        for lik, table in zip(liks, shared.tables(a, b, tau=-89.0, miss_prob=0.05, scale2=k)):
            assert np.array_equal(lik(a, b, tau=-89.0, miss_prob=0.05, scale2=k, table=table),
                                  lik(a, b, tau=-89.0, miss_prob=0.05, scale2=k))

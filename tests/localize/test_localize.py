"""Localization: the GP against scikit-learn, exact calibration, the localizers end to end,
the error cases, model files and the public data set importers."""

from __future__ import annotations

import gzip
import json

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import minimize

from fpkit import gp
from fpkit.buildings import Building
from fpkit.cli import main
from fpkit.importers.fingerprint_sets import (
    FingerprintFormatError,
    import_fingerprints,
    read_uji_longterm,
    read_ujiindoorloc,
)
from fpkit.localize import (
    FingerprintSet,
    GPLocalizer,
    LocalizeError,
    WKNNLocalizer,
    load_training,
    read_test,
)
from fpkit.localize.calibration import (
    TransformEvidence,
    TransformPrior,
    fit_device_transform,
    fit_sensitivity,
    loglik_fixed,
    loglik_grid,
    pooled_prior,
    unheard_logprob,
)
from fpkit.localize.floors import smooth_floor_posteriors
from fpkit.localize.run import localize, write_predictions
from fpkit.localize.wknn import REPRESENTATIONS, represent
from tests.conftest import real_data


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
    assert sum(len(c) for c, _, _ in ev.cells) == 0
    assert ev.n_readings == pytest.approx(2.0)


# ------------------------------------------------------------------ a synthetic floor
def _floor(seed=0, n_ap=30):
    rng = np.random.default_rng(seed)
    ap = rng.uniform([0, 0], [60, 30], (n_ap, 2))
    ring = np.array([[0, 0], [60, 0], [60, 30], [0, 30], [0, 0]], float)
    b = Building("B", "test", (1,), None, ring)

    def rss(xy, a=1.0, bb=0.0, noise=1.5):
        d = np.linalg.norm(np.asarray(xy)[:, None] - ap[None], axis=2)
        v = -35 - 22 * np.log10(d + 1) + rng.normal(0, noise, d.shape)
        return np.where(v > -92, a * v + bb, np.nan)

    def fpset(xy, values, prefix, building="B", floor=1, device="survey"):
        ids = [f"{prefix}{i}" for i in range(len(xy))]
        meta = pd.DataFrame({"fp_id": ids, "building_id": building,
                             "floor": pd.array([floor] * len(ids), dtype="Int32"),
                             "device_model": device, "x_m": xy[:, 0], "y_m": xy[:, 1]})
        r, c = np.nonzero(np.isfinite(values))
        rss_df = pd.DataFrame({"fp_id": np.array(ids)[r], "bssid": [f"ap{j:02d}" for j in c],
                               "rss_dbm": values[r, c]})
        return FingerprintSet(meta, rss_df)

    gx, gy = np.meshgrid(np.arange(2, 60, 4.0), np.arange(2, 30, 4.0))
    train_xy = np.column_stack([gx.ravel(), gy.ravel()])
    return b, rss, fpset, train_xy


def test_calibration_recovers_a_known_device_and_the_position():
    """A device reading 0.9 y - 12 dBm. Over the readings' range a and b trade off against
    each other, so what must be recovered is the transform itself (within 2 dB where the
    readings are) and the positions."""
    b, rss, fpset, train_xy = _floor()
    train = fpset(train_xy, rss(train_xy), "t")
    model = GPLocalizer(grid_m=1.0, min_std_dbm=2.0).fit(train, {"B": b})
    test_xy = train_xy[::7] + 0.5                      # on reference points (grid centres)
    test = fpset(test_xy, rss(test_xy, a=0.9, bb=-12.0, noise=0.5), "q", device="other")
    p = model.predict(test)
    assert p["reason"].isna().all()
    for y in (-80.0, -65.0, -50.0):
        est = np.median(p["a"] * y + p["b"])
        assert est == pytest.approx(0.9 * y - 12, abs=2.0), y
    assert p["error_m"].mean() < 2.0
    model.calibrate = False
    q = model.predict(test)
    assert q["error_m"].mean() > 3 * p["error_m"].mean()
    assert (q["a"] == 1).all() and (q["b"] == 0).all()


@pytest.mark.parametrize("estep", ["censored", "localizer"])
def test_one_transform_per_device_and_each_calibration_mode(estep):
    """Two devices (0.9 y - 12 and 1.1 y + 6): one transform each, shared by its fingerprints,
    near the truth over the readings' range, with either E step; every mode locates them
    better than none."""
    b, rss, fpset, train_xy = _floor(seed=1)
    train = fpset(train_xy, rss(train_xy), "t")
    model = GPLocalizer(grid_m=1.0, min_std_dbm=2.0, device_estep=estep).fit(train, {"B": b})
    xy = train_xy[::3] + 0.5
    d1 = fpset(xy, rss(xy, a=0.9, bb=-12.0, noise=1.0), "p", device="one")
    d2 = fpset(xy, rss(xy, a=1.1, bb=6.0, noise=1.0), "q", device="two")
    test = FingerprintSet(pd.concat([d1.meta, d2.meta], ignore_index=True),
                          pd.concat([d1.rss, d2.rss]))
    p = model.predict(test)
    dev = test.meta["device_model"].to_numpy()
    for name, (ta, tb) in (("one", (0.9, -12.0)), ("two", (1.1, 6.0))):
        q = p[dev == name]
        assert q["a"].nunique() == 1 and q["b"].nunique() == 1
        for y in (-80.0, -60.0):
            assert q["a"].iloc[0] * y + q["b"].iloc[0] == pytest.approx(ta * y + tb, abs=2.5)
    errs = {}
    for mode in ("device", "fingerprint"):
        model.calibration = mode
        errs[mode] = model.predict(test)["error_m"].mean()
    model.calibrate = False
    errs["none"] = model.predict(test)["error_m"].mean()
    assert errs["device"] < 2.0 and errs["fingerprint"] < 2.5, errs
    assert errs["none"] > 2 * errs["device"], errs
    model.calibration = "neither"
    with pytest.raises(LocalizeError, match="calibration must be one of"):
        model.predict(test)


def test_posterior_mean_and_map_estimates():
    b, rss, fpset, train_xy = _floor(seed=2)
    train = fpset(train_xy, rss(train_xy), "t")
    xy = train_xy[::4] + 1.0
    test = fpset(xy, rss(xy, noise=1.0), "q")
    mean = GPLocalizer(grid_m=1.0, wknn_weight=0.0).fit(train, {"B": b})   # the GP's own
    assert mean.wknn_ is None
    pm = mean.predict(test)
    mean.estimate = "map"
    pmap = mean.predict(test)
    fm = mean.floors_[("B", 1)]
    # the MAP estimate is a reference point; the mean is near it (at the floor's edge the
    # mean is pulled inwards: points on one side only)
    grid = {tuple(r) for r in fm.grid_xy}
    assert all(tuple(r) in grid for r in pmap[["x_m", "y_m"]].to_numpy())
    assert np.median(np.hypot(pm.x_m - pmap.x_m, pm.y_m - pmap.y_m)) < 2.0
    assert pm["error_m"].mean() < 2.5 and pmap["error_m"].mean() < 2.5
    # a hot posterior (temperature -> 0) is the MAP point (at the same transforms: the
    # device transforms' EM weighs its evidence by the temperature too)
    mean.calibrate = False
    pmap = mean.predict(test)
    mean.estimate, mean.temperature = "mean", 1e-6
    np.testing.assert_allclose(mean.predict(test)[["x_m", "y_m"]].to_numpy(),
                               pmap[["x_m", "y_m"]].to_numpy(), atol=1e-6)


def test_fingerprint_at_a_reference_point_is_located_there():
    b, rss, fpset, train_xy = _floor(seed=3)
    train = fpset(train_xy, rss(train_xy, noise=0.0), "t")
    model = GPLocalizer(grid_m=2.0, calibrate=False, support_m=None, estimate="map",
                        wknn_weight=0.0).fit(train, {"B": b})
    fm = model.floors_[("B", 1)]
    pts = fm.grid_xy[[10, 100, 200]]
    test = FingerprintSet(
        pd.DataFrame({"fp_id": ["a", "b", "c"], "building_id": "B",
                      "floor": pd.array([1, 1, 1], dtype="Int32"), "device_model": "x",
                      "x_m": pts[:, 0], "y_m": pts[:, 1]}),
        pd.DataFrame({"fp_id": np.repeat(["a", "b", "c"], len(fm.bssids)),
                      "bssid": fm.bssids * 3,
                      "rss_dbm": fm.mu[[10, 100, 200]].ravel().astype(float)}))
    p = model.predict(test)
    np.testing.assert_allclose(p[["x_m", "y_m"]].to_numpy(), pts)


def test_the_estimate_blends_the_gp_with_its_wknn_companion():
    """The default estimate is 0.8 x the GP's + 0.2 x a WKNN companion's, located on the same
    floor: the companion is the tuned WKNNLocalizer of the same training fingerprints (same
    settings, same positions), fitted in the floors' fit units; ``wknn_weight=0`` is the GP
    alone and fits no companion; the weight is checked."""
    b, rss, fpset, train_xy = _floor(seed=6)
    rng = np.random.default_rng(0)
    train_xy = np.vstack([train_xy, train_xy + rng.normal(0, 0.5, train_xy.shape)])
    train = fpset(train_xy, rss(train_xy), "t")
    xy = train_xy[::7] + 1.0
    test = fpset(xy, rss(xy, a=0.9, bb=-4), "q")
    model = GPLocalizer(grid_m=2.0).fit(train, {"B": b})
    assert model.wknn_weight == 0.2
    alone = GPLocalizer(grid_m=2.0, wknn_weight=0.0).fit(train, {"B": b})
    assert alone.wknn_ is None
    alone.wknn_weight = 0.2                   # no companion to blend with: said, not ignored
    with pytest.raises(LocalizeError, match="fitted without a WKNN companion"):
        alone.predict(test)
    alone.wknn_weight = 0.0
    wk = WKNNLocalizer().fit(train, {"B": b})
    c = model.wknn_
    assert (c.k_, c.weights_, c.representation_, c.unheard_dbm_) == \
        (wk.k_, wk.weights_, wk.representation_, wk.unheard_dbm_)
    assert c.cv_error_ == pytest.approx(wk.cv_error_)
    p, g, w = model.predict(test), alone.predict(test), wk.predict(test)
    np.testing.assert_allclose(p[["x_m", "y_m"]].to_numpy(),
                               0.8 * g[["x_m", "y_m"]].to_numpy()
                               + 0.2 * w[["x_m", "y_m"]].to_numpy(), atol=1e-9)
    pd.testing.assert_frame_equal(p[["a", "b", "loglik", "floor"]],
                                  g[["a", "b", "loglik", "floor"]])
    model.wknn_weight = 0.0
    np.testing.assert_allclose(model.predict(test)[["x_m", "y_m"]].to_numpy(),
                               g[["x_m", "y_m"]].to_numpy())
    for bad in (-0.1, 1.5, "half"):
        model.wknn_weight = bad
        with pytest.raises(LocalizeError, match="wknn_weight"):
            model.predict(test)


def test_unknown_floor_and_no_common_ap_get_a_reason_and_the_rest_are_located():
    b, rss, fpset, train_xy = _floor()
    model = GPLocalizer(grid_m=2.0).fit(fpset(train_xy, rss(train_xy), "t"), {"B": b})
    good = fpset(train_xy[:2], rss(train_xy[:2]), "g")
    other = fpset(train_xy[:1], rss(train_xy[:1]), "u", floor=7)
    alien = FingerprintSet(pd.DataFrame({"fp_id": ["z"], "building_id": "B",
                                         "floor": pd.array([1], dtype="Int32"),
                                         "device_model": "x", "x_m": [1.0], "y_m": [1.0]}),
                           pd.DataFrame({"fp_id": ["z"], "bssid": ["ff:ff"], "rss_dbm": [-50.0]}))
    nofloor = fpset(train_xy[3:4], rss(train_xy[3:4]), "n", building=None, floor=pd.NA)
    # fingerprints that heard nothing, one on a given floor and one without building and floor
    empty = FingerprintSet(pd.concat([fpset(train_xy[:1], rss(train_xy[:1]), "e").meta,
                                      nofloor.meta.assign(fp_id="h0")], ignore_index=True),
                           nofloor.rss.iloc[:0])
    parts = (good, other, alien, nofloor, empty)
    test = FingerprintSet(pd.concat([g.meta for g in parts], ignore_index=True),
                          pd.concat([g.rss for g in parts]))
    for loc in (model, WKNNLocalizer(k=2, weights="uniform").fit(
            fpset(train_xy, rss(train_xy), "t"), {"B": b})):
        p = loc.predict(test).set_index("fp_id")
        assert p.loc[["g0", "g1", "n0"], "x_m"].notna().all()
        assert p.at["n0", "floor_source"] == "predicted" and p.at["n0", "floor"] == 1
        assert "unknown building/floor 'B'/7" in p.at["u0", "reason"]
        assert "no AP in common" in p.at["z", "reason"] and np.isnan(p.at["z", "x_m"])
        assert (p.loc[["e0", "h0"], "reason"] == "no readings: the fingerprint heard no "
                "access point").all() and p.loc[["e0", "h0"], "x_m"].isna().all()
        assert p.at["e0", "floor"] == 1 and pd.isna(p.at["h0", "building_id"])


def test_a_predicted_floor_sharing_no_ap_falls_back_to_the_next_that_does():
    """Floor 1 hears AP a weakly, floor 2 AP b strongly. A fingerprint hearing only b, weakly,
    is nearest to floor 1 in RSS space (all of it near the unheard level), so the classifier
    says floor 1; floor 1's model has no AP it heard, so it is located on floor 2."""
    ring = np.array([[0, 0], [30, 0], [30, 20], [0, 20], [0, 0]], float)
    b = Building("B", "b", (1, 2), None, ring)
    rng = np.random.default_rng(1)
    xy = rng.uniform([2, 2], [28, 18], (24, 2))
    floors = np.repeat([1, 2], 12)
    meta = pd.DataFrame({"fp_id": [f"t{i}" for i in range(24)], "building_id": "B",
                         "floor": pd.array(floors, dtype="Int32"), "device_model": "d",
                         "x_m": xy[:, 0], "y_m": xy[:, 1]})
    level = np.where(floors == 1, -99.0, -40.0) + rng.normal(0, 0.3, 24)
    rss = pd.DataFrame({"fp_id": meta["fp_id"], "bssid": np.where(floors == 1, "a", "b"),
                        "rss_dbm": level})
    train = FingerprintSet(meta, rss)
    test = FingerprintSet(
        pd.DataFrame({"fp_id": ["q"], "building_id": [None], "floor": pd.array([pd.NA],
                      dtype="Int32"), "device_model": "d", "x_m": [5.0], "y_m": [5.0]}),
        pd.DataFrame({"fp_id": ["q"], "bssid": ["b"], "rss_dbm": [-99.0]}))
    for loc in (GPLocalizer(grid_m=2.0, min_heard=3).fit(train, {"B": b}),
                WKNNLocalizer(k=3).fit(train, {"B": b})):
        assert loc.floor_classifier_.predict(test) == [("B", 1)]
        assert loc.floor_classifier_.rank(test)[0] == [("B", 1), ("B", 2)]
        p = loc.predict(test).set_index("fp_id")
        assert p.at["q", "floor"] == 2 and p.at["q", "floor_source"] == "predicted"
        assert np.isfinite(p.at["q", "x_m"]) and pd.isna(p.at["q", "reason"])


def test_sensitivity_fit_by_brute_force_and_recovery():
    """A device reporting an AP with probability (1 - eps) Phi((mu - tau) / s): the fitted
    level is the brute-force argmax of the Bernoulli log-likelihood, and close to tau."""
    from scipy.stats import norm
    rng = np.random.default_rng(11)
    mu = rng.uniform(-105, -50, 3000)
    s2 = rng.uniform(16, 49, 3000)
    heard = rng.uniform(size=3000) < 0.95 * norm.cdf((mu + 87.0) / np.sqrt(s2))
    levels = np.arange(-100, -74.9, 0.5)
    est = fit_sensitivity(heard, mu, s2, levels=levels, miss_prob=0.05)
    brute = []
    for t in levels:
        p = 0.95 * norm.cdf((mu - t) / np.sqrt(s2))
        brute.append(np.log(np.where(heard, p, 1 - p)).sum())
    assert est == levels[int(np.argmax(brute))]
    assert abs(est + 87.0) <= 1.5


def test_floor_scores_fit_one_censoring_level_per_device(caplog):
    """Two phones locate on one map: one reports what the survey phone did, the other nothing
    below -70 dBm. Each gets its own level (the deaf one a higher one), its rows are scored
    exactly as at that fixed level, and fingerprints without a device model at
    ``sensitivity_dbm``."""
    import logging
    import re
    b, rss, fpset, train_xy = _floor(seed=3)
    model = GPLocalizer(grid_m=2.0).fit(fpset(train_xy, rss(train_xy), "t"), {"B": b})
    xy = train_xy[::3] + 1.0
    deaf = rss(xy)
    deaf[deaf < -70] = np.nan
    parts = [fpset(xy, rss(xy), "k", device="keen"), fpset(xy, deaf, "d", device="deaf"),
             fpset(xy, rss(xy), "n", device=None)]
    test = FingerprintSet(pd.concat([p.meta for p in parts], ignore_index=True),
                          pd.concat([p.rss for p in parts]))
    with caplog.at_level(logging.INFO, logger="fpkit.localize.gp_localizer"):
        _, scores = model.floor_scores(test)
    level = {m.group(1): float(m.group(2)) for m in (
        re.search(r"device (\w+): floor-score censoring level (\S+) dBm", r.getMessage())
        for r in caplog.records) if m}
    assert set(level) == {"keen", "deaf"} and level["deaf"] >= level["keen"] + 5
    n = len(xy)
    for i, tau in enumerate([level["keen"], level["deaf"], model.sensitivity_dbm]):
        model.floor_sensitivity = tau
        np.testing.assert_allclose(scores[i * n:(i + 1) * n], model.floor_scores(parts[i])[1],
                                   rtol=1e-5)
    model.floor_sensitivity = "loud"
    with pytest.raises(LocalizeError, match="floor_sensitivity"):
        model.predict(test)


def _two_floors(seed: int = 5):
    """Two floors over one building, fitted: floor 1 hears APs 0-14, floor 2 APs 10-29.
    Returns (model, rss, fpset, train_xy) as :func:`_floor`."""
    b, rss, fpset, train_xy = _floor(seed=seed)
    b = Building("B", "test", (1, 2), None, b.perimeter_xy)
    v1, v2 = rss(train_xy), rss(train_xy)
    v1[:, 15:] = np.nan
    v2[:, :10] = np.nan
    t1, t2 = fpset(train_xy, v1, "a", floor=1), fpset(train_xy, v2, "b", floor=2)
    train = FingerprintSet(pd.concat([t1.meta, t2.meta], ignore_index=True),
                           pd.concat([t1.rss, t2.rss]))
    return GPLocalizer(grid_m=2.0).fit(train, {"B": b}), rss, fpset, train_xy


def test_floors_by_likelihood_compare_every_floor_on_the_same_aps():
    """Two floors over one building: floor 1 hears APs 0-14, floor 2 hears 10-29. A
    fingerprint from either floor, its floor hidden, is scored on both models over all 30 APs
    (an AP a floor never heard has a flat map at the unheard level there): its own floor wins,
    where the k-NN vote and the likelihood agree, and the scores are log-likelihoods averaged
    over the reference points and the fingerprint attenuations (checked against a direct
    computation)."""
    from scipy.special import logsumexp
    model, rss, fpset, train_xy = _two_floors()
    xy = train_xy[::9] + 1.0
    q1, q2 = rss(xy), rss(xy)
    q1[:, 15:] = np.nan
    q2[:, :10] = np.nan
    s1, s2 = fpset(xy, q1, "p", building=None, floor=pd.NA), \
        fpset(xy, q2, "q", building=None, floor=pd.NA)
    test = FingerprintSet(pd.concat([s1.meta, s2.meta], ignore_index=True),
                          pd.concat([s1.rss, s2.rss]))
    model.floor_sensitivity = -100.0       # the device's own level: next test
    keys, scores = model.floor_scores(test)
    assert keys == [("B", 1), ("B", 2)]
    truth = np.repeat([0, 1], len(xy))
    assert (scores.argmax(axis=1) == truth).all()
    p = model.predict(test)
    assert (p["floor"].to_numpy() == truth + 1).all()
    assert (p["floor_source"] == "predicted").all() and p["x_m"].notna().all()
    # direct: floor 1's map over all 30 APs, flat where floor 1 never heard the AP
    fm = model.floors_[("B", 1)]
    aps = [f"ap{j:02d}" for j in range(30)]
    mu = np.full((len(fm.grid_xy), 30), -100.0)
    s2 = np.full((len(fm.grid_xy), 30), 25.0)
    cols = [aps.index(a) for a in fm.bssids]
    mu[:, cols], s2[:, cols] = fm.mu, np.maximum(fm.s2, 25.0)
    o = test.matrix(aps, np.nan)
    h = np.isfinite(o)
    assert model.floor_attenuation_db == (0.0, 3.0, 6.0)
    deltas = np.array([0.0, 3.0, 6.0])
    prior = np.exp(-0.5 * (deltas / model.floor_attenuation_sd_db) ** 2)
    per_delta = []
    for delta, w in zip(deltas, prior / prior.sum()):
        # attenuated by delta: the map reads delta above the phone, and the phone's level
        # (-100) is -100 + delta on the map's scale
        ll = loglik_fixed(np.where(h, o + delta, -100.0), mu, s2, a=1.0, b=0.0, heard=h,
                          unheard_logp=unheard_logprob(mu, s2, sensitivity_dbm=-100 + delta))
        per_delta.append(np.log(w) + logsumexp(ll, axis=1) - np.log(len(mu)))
    np.testing.assert_allclose(scores[:, 0], logsumexp(per_delta, axis=0), rtol=1e-4)
    model.floor_attenuation_db = (0.0,)
    np.testing.assert_allclose(model.floor_scores(test)[1][:, 0], per_delta[0] - np.log(
        prior[0] / prior.sum()), rtol=1e-4)
    for bad in ((), ("3 dB",), (np.nan,)):
        model.floor_attenuation_db = bad
        with pytest.raises(LocalizeError, match="floor_attenuation_db"):
            model.predict(test)
    model.floor_attenuation_db, model.floor_attenuation_sd_db = (0.0, 3.0, 6.0), 0.0
    with pytest.raises(LocalizeError, match="floor_attenuation_sd_db"):
        model.predict(test)
    model.floor_attenuation_sd_db = 6.0
    model.floor_method = "knn"
    assert (model.predict(test)["floor"].to_numpy() == truth + 1).all()


def test_floor_consensus_is_mean_field_on_the_neighbour_graph_by_hand():
    """Neighbour consensus against a loop-by-loop computation: each fingerprint's k nearest
    others (Euclidean), weights coupling * exp(-d^2 / 2 scale^2), mean-field rounds from the
    tempered posteriors. Three scans of one spot outvote the weak evidence of a fourth;
    a scan far from every other keeps its own floor; k = 0 is each fingerprint's own
    posterior, and a row no floor explains is uniform."""
    from scipy.special import log_softmax
    rng = np.random.default_rng(4)
    spot = np.array([40.0, 30.0, 0.0, 20.0])
    X = np.vstack([spot + rng.normal(0, 2, (4, 4)), [[0.0, 0.0, 150.0, 100.0]]])
    S = np.array([[-50.0, -60.0], [-52.0, -62.0], [-51.0, -59.0], [-60.0, -57.0],
                  [-70.0, -64.0]])           # scan 3 alone reads closer to floor 1
    k, c, h, T, it = 3, 1.0, 100.0, 3.0, 3
    got = smooth_floor_posteriors(S, X, k=k, coupling=c, scale_db=h, temperature=T,
                                  iterations=it)
    L = log_softmax(S / T, axis=1)
    out = L.copy()
    for _ in range(it):
        q = np.exp(out)
        new = np.empty_like(L)
        for i in range(len(X)):
            d = np.array([np.linalg.norm(X[i] - X[j]) if j != i else np.inf
                          for j in range(len(X))])
            field = sum(c * np.exp(-0.5 * (d[j] / h) ** 2) * q[j] for j in np.argsort(d)[:k])
            new[i] = L[i] + field
        out = new - np.log(np.exp(new).sum(axis=1, keepdims=True))
    np.testing.assert_allclose(got, out, rtol=1e-10)
    assert list(L.argmax(axis=1)) == [0, 0, 0, 1, 1]
    assert list(got.argmax(axis=1)) == [0, 0, 0, 0, 1]
    np.testing.assert_allclose(smooth_floor_posteriors(S, X, k=0, temperature=T), L)
    dead = smooth_floor_posteriors(np.array([[-np.inf, -np.inf], [-1.0, -2.0]]),
                                   np.eye(2), k=0)
    np.testing.assert_allclose(dead[0], np.log([0.5, 0.5]))
    one = smooth_floor_posteriors(S[:1], X[:1], k=10)            # nobody to agree with
    np.testing.assert_allclose(one, log_softmax(S[:1], axis=1))


def test_floor_posteriors_predict_a_test_set_s_floors_together():
    """``GPLocalizer.floor_posteriors`` is the floor scores, tempered, through the neighbour
    consensus over the test set's readings (dB above -105 dBm); predictions with the floor
    hidden follow it, ``floor_neighbours=0`` ranks by the scores alone, and bad settings
    are named."""
    from scipy.special import log_softmax

    from fpkit.localize.floors import NEIGHBOUR_FILL_DBM, rss_offsets
    model, rss, fpset, train_xy = _two_floors()
    xy = train_xy[::5] + 1.0
    q = rss(xy)
    q[:, :10] = np.nan
    n = len(xy) // 2                    # two phones: neighbours only among a phone's own
    parts = [fpset(xy[:n], q[:n], "p", building=None, floor=pd.NA, device="one"),
             fpset(xy[n:], q[n:], "q", building=None, floor=pd.NA, device=None)]
    test = FingerprintSet(pd.concat([p.meta for p in parts], ignore_index=True),
                          pd.concat([p.rss for p in parts]))
    keys, scores = model.floor_scores(test)
    _, post = model.floor_posteriors(test)
    X = rss_offsets(test, sorted(set(test.rss["bssid"])), NEIGHBOUR_FILL_DBM)
    for rows in (np.arange(n), np.arange(n, len(xy))):
        np.testing.assert_allclose(post[rows], smooth_floor_posteriors(
            scores[rows], X[rows], k=10, coupling=1.0, scale_db=100.0,
            temperature=model.temperature))
    assert not np.allclose(post, smooth_floor_posteriors(scores, X, k=10, temperature=3.0))
    assert (post.argmax(axis=1) == 1).all()
    assert (model.predict(test)["floor"] == 2).all()
    model.floor_neighbours = 0
    np.testing.assert_allclose(model.floor_posteriors(test)[1],
                               log_softmax(scores / model.temperature, axis=1))
    for name, bad in (("floor_neighbours", -1), ("floor_neighbours", 2.5),
                      ("floor_coupling", -1.0), ("floor_neighbour_scale_db", 0.0)):
        setattr(model, name, bad)
        with pytest.raises(LocalizeError, match=name):
            model.predict(test)
        setattr(model, name, GPLocalizer().get_params()[name])


def test_wknn_hand_case():
    ring = np.array([[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]], float)
    b = Building("B", "b", (1,), None, ring)
    meta = pd.DataFrame({"fp_id": ["p", "q", "r"], "building_id": "B",
                         "floor": pd.array([1, 1, 1], dtype="Int32"), "device_model": "d",
                         "x_m": [0.0, 4.0, 8.0], "y_m": [0.0, 0.0, 0.0]})
    rss = pd.DataFrame({"fp_id": ["p", "q", "r"], "bssid": ["a", "a", "a"],
                        "rss_dbm": [-40.0, -60.0, -80.0]})
    train = FingerprintSet(meta, rss)
    test = FingerprintSet(meta.iloc[:1].assign(fp_id="t"),
                          pd.DataFrame({"fp_id": ["t"], "bssid": ["a"], "rss_dbm": [-55.0]}))
    p = WKNNLocalizer(k=2, weights="distance", representation="raw").fit(
        train, {"B": b}).predict(test)
    # neighbours q (5 dB away, 4 m) and p (15 dB, 0 m): weights 1/5 and 1/15
    assert p.at[0, "x_m"] == pytest.approx((4 / 5 + 0 / 15) / (1 / 5 + 1 / 15))
    w = WKNNLocalizer().fit(train, {"B": b})
    assert w.k_ in w.k_grid and w.weights_ in ("distance", "uniform")
    assert w.representation_ in REPRESENTATIONS and np.isfinite(w.cv_error_)
    with pytest.raises(LocalizeError, match="unknown RSS representation 'log'"):
        WKNNLocalizer(representation="log").fit(train, {"B": b})


def test_wknn_representations_by_hand():
    X = np.array([[-105.0, -81.0, -57.0]])
    np.testing.assert_allclose(represent(X, "positive", -105.0), [[0, 24, 48]])
    np.testing.assert_allclose(represent(X, "exponential", -105.0),
                               [[1, np.e, np.e ** 2]] / np.exp(105 / 24))
    np.testing.assert_allclose(represent(X, "powed", -105.0),
                               [[0, (24 / 105) ** np.e, (48 / 105) ** np.e]])
    np.testing.assert_array_equal(represent(X, "raw", -105.0), X)


def test_model_file_round_trip_and_refusals(tmp_path):
    b, rss, fpset, train_xy = _floor()
    model = GPLocalizer(grid_m=2.0).fit(fpset(train_xy, rss(train_xy), "t"), {"B": b})
    test = fpset(train_xy[::5] + 1, rss(train_xy[::5] + 1, a=0.9, bb=-4), "q")
    f = model.save(tmp_path / "m.npz")
    again = GPLocalizer.load(f)
    pd.testing.assert_frame_equal(model.predict(test), again.predict(test))
    model.floor_attenuation_db = np.arange(0, 9, 3)           # any real sequence, saved as JSON
    assert GPLocalizer.load(model.save(tmp_path / "m2.npz")).floor_attenuation_db == \
        (0.0, 3.0, 6.0)
    model.floor_attenuation_db = (0.0, 3.0, 6.0)
    with np.load(f, allow_pickle=False) as z:                  # arrays and JSON only
        assert json.loads(bytes(z["header"]).decode())["format"] == "fpkit-gp-localizer"
    other = tmp_path / "notes.npz"
    other.write_bytes(b"my notes")
    with pytest.raises(LocalizeError, match="not an fpkit model; not overwriting"):
        model.save(other)
    assert other.read_bytes() == b"my notes"
    with pytest.raises(LocalizeError, match="not an fpkit model file"):
        GPLocalizer.load(other)
    with pytest.raises(LocalizeError, match="not fitted"):
        GPLocalizer().predict(test)
    # a version-1 file (before the censored model) loads with the settings it was made with
    with np.load(f, allow_pickle=False) as z:
        arrays = dict(z)
    h = json.loads(bytes(arrays["header"]).decode())
    h["version"] = 1
    h["params"] = {k: v for k, v in h["params"].items()
                   if k not in ("unheard", "calibration", "estimate", "temperature",
                                "sensitivity_dbm", "miss_prob", "device_iters")}
    h["params"]["top_k"] = 1
    arrays["header"] = np.frombuffer(json.dumps(h).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v1.npz", **arrays)
    v1 = GPLocalizer.load(tmp_path / "v1.npz")
    assert (v1.unheard, v1.calibration, v1.estimate) == ("fill", "fingerprint", "map")
    # a version-2 file (before per-device floor levels) scores floors at its sensitivity
    assert again.floor_sensitivity == "device"
    h2 = json.loads(bytes(dict(np.load(f))["header"]).decode())
    h2["version"] = 2
    del h2["params"]["floor_sensitivity"]
    arrays["header"] = np.frombuffer(json.dumps(h2).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v2.npz", **arrays)
    assert GPLocalizer.load(tmp_path / "v2.npz").floor_sensitivity == -100.0
    # a version-3 file (before the fingerprint attenuations) scores floors without them
    assert again.floor_attenuation_db == (0.0, 3.0, 6.0)
    h3 = json.loads(bytes(dict(np.load(f))["header"]).decode())
    h3["version"] = 3
    del h3["params"]["floor_attenuation_db"], h3["params"]["floor_attenuation_sd_db"]
    arrays["header"] = np.frombuffer(json.dumps(h3).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v3.npz", **arrays)
    assert GPLocalizer.load(tmp_path / "v3.npz").floor_attenuation_db == (0.0,)
    # a version-4 file (before the neighbour consensus) predicts each floor on its own
    assert again.floor_neighbours == 10
    h4 = json.loads(bytes(dict(np.load(f))["header"]).decode())
    h4["version"] = 4
    for name in ("floor_neighbours", "floor_coupling", "floor_neighbour_scale_db"):
        del h4["params"][name]
    arrays["header"] = np.frombuffer(json.dumps(h4).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v4.npz", **arrays)
    assert GPLocalizer.load(tmp_path / "v4.npz").floor_neighbours == 0
    # a version-5 file (before the WKNN companion) gives the GP's own estimate
    assert again.wknn_weight == 0.2 and again.wknn_ is not None
    h5 = json.loads(bytes(dict(np.load(f))["header"]).decode())
    h5["version"] = 5
    del h5["params"]["wknn_weight"], h5["wknn"]
    arrays["header"] = np.frombuffer(json.dumps(h5).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v5.npz", **arrays)
    v5 = GPLocalizer.load(tmp_path / "v5.npz")
    assert v5.wknn_weight == 0.0 and v5.wknn_ is None
    h["version"] = 99
    arrays["header"] = np.frombuffer(json.dumps(h).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v99.npz", **arrays)
    with pytest.raises(LocalizeError, match="newer than this fpkit reads"):
        GPLocalizer.load(tmp_path / "v99.npz")


# ------------------------------------------------------------------ test files and the CLI
def _test_file(tmp_path, df, name="test.parquet"):
    p = tmp_path / name
    df.to_parquet(p)
    return p


def test_read_test_errors(tmp_path):
    with pytest.raises(LocalizeError, match="no such test file"):
        read_test(tmp_path / "missing.parquet")
    bad = tmp_path / "bad.parquet"
    bad.write_text("not parquet")
    with pytest.raises(LocalizeError, match="not a readable parquet"):
        read_test(bad)
    with pytest.raises(LocalizeError, match="missing column.*rss_dbm"):
        read_test(_test_file(tmp_path, pd.DataFrame({"fp_id": ["a"], "bssid": ["x"]})))
    with pytest.raises(LocalizeError, match="no rows"):
        read_test(_test_file(tmp_path, pd.DataFrame({"fp_id": pd.Series([], dtype=str),
                                                     "bssid": pd.Series([], dtype=str),
                                                     "rss_dbm": pd.Series([], dtype=float)})))
    with pytest.raises(LocalizeError, match=r"not a finite number in 1 row\(s\), e.g. rows \[1\]"):
        read_test(_test_file(tmp_path, pd.DataFrame({"fp_id": ["a", "a"], "bssid": ["x", "y"],
                                                     "rss_dbm": ["-50", "loud"]})))
    t = read_test(_test_file(tmp_path, pd.DataFrame(
        {"fp_id": ["a", "a", "a"], "bssid": ["X", "x", "y"], "rss_dbm": [-50, -60, -70]})))
    assert t.rss.set_index("bssid").at["x", "rss_dbm"] == -55   # repeated readings averaged
    assert t.meta["building_id"].isna().all() and np.isnan(t.meta.at[0, "x_m"])


@pytest.mark.slow
def test_demo_localization_calibrated_beats_uncalibrated(demo_dataset, tmp_path):
    ds, test = demo_dataset.ds, demo_dataset.test
    cal = localize(test, train=ds, out=tmp_path / "p.parquet")
    unc = localize(test, train=ds, out=tmp_path / "q.parquet", calibrate=False)
    e1, e0 = cal.predictions["error_m"], unc.predictions["error_m"]
    assert e1.notna().all() and len(e1) == 216
    assert e1.mean() < e0.mean() and e1.mean() < 5.0
    assert (tmp_path / "p-cdf.png").stat().st_size > 10_000
    assert "Table 6.7" in cal.summary() and "all" in cal.table.index
    # lat/lon of the estimates in the buildings' frames
    assert cal.predictions["lat_deg"].between(43, 44).all()


@pytest.mark.slow
def test_cli_localize(demo_dataset, tmp_path, capsys, monkeypatch):
    ds, test = demo_dataset.ds, demo_dataset.test
    out = tmp_path / "pred.parquet"
    assert main(["localize", "--test", str(test), "--train", str(ds), "--out", str(out),
                 "--save-model", str(tmp_path / "m.npz")]) == 0
    assert "Table 6.7" in capsys.readouterr().out
    # the saved model gives the same answer without refitting; the earlier file is not
    # replaced without --overwrite
    assert main(["localize", "--test", str(test), "--model", str(tmp_path / "m.npz"),
                 "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(["localize", "--test", str(test), "--model", str(tmp_path / "m.npz"),
                 "--out", str(out), "--overwrite"]) == 0
    # a file fpkit did not write is never replaced
    mine = tmp_path / "mine.parquet"
    pd.DataFrame({"x": [1]}).to_parquet(mine)
    assert main(["localize", "--test", str(test), "--model", str(tmp_path / "m.npz"),
                 "--out", str(mine), "--overwrite"]) == 2
    assert "not written by fpkit" in capsys.readouterr().err
    # no default dataset where we run
    monkeypatch.chdir(tmp_path)
    assert main(["localize", "--test", str(test)]) == 2
    err = capsys.readouterr().err
    assert "run fpkit demo first" in err and len(err.strip().splitlines()) == 1
    # an unknown floor: exit 5 (results missing), the rest located
    df = pd.read_parquet(test)
    df.loc[df.fp_id == df.fp_id.iloc[0], "floor"] = 9
    f = _test_file(tmp_path, df, "t9.parquet")
    assert main(["localize", "--test", str(f), "--train", str(ds), "--out",
                 str(tmp_path / "t9-pred.parquet")]) == 5
    assert "not located (1): unknown building/floor 'ENG'/9" in capsys.readouterr().out


def test_write_predictions_is_atomic_and_marked(tmp_path):
    p = write_predictions(pd.DataFrame({"fp_id": ["a"]}), tmp_path / "x.parquet")
    import pyarrow.parquet as pq
    assert pq.read_schema(p).metadata[b"fpkit"] == b"fpkit-predictions"
    assert not list(tmp_path.glob("*.tmp"))


# ------------------------------------------------------------------ importers
def test_ujiindoorloc_reader_and_import(tmp_path):
    f = tmp_path / "trainingData.csv"
    f.write_text("WAP001,WAP002,LONGITUDE,LATITUDE,FLOOR,BUILDINGID,SPACEID,RELATIVEPOSITION,"
                 "USERID,PHONEID,TIMESTAMP\n"
                 "-60,100,-7600.5,4864900.0,1,0,101,2,3,13,1371713733\n"
                 "100,-80,-7610.5,4864910.0,1,0,102,2,3,13,1371713740\n")
    fp, rss = read_ujiindoorloc(f)
    assert fp[["x_m", "y_m"]].to_numpy().tolist() == [[-7600.5, 4864900.0], [-7610.5, 4864910.0]]
    assert fp["device_model"].tolist() == ["phone13", "phone13"]
    assert fp["participant_id"].tolist() == ["user3", "user3"]
    assert rss[["bssid", "rss_dbm"]].to_numpy().tolist() == [["wap001", -60.0], ["wap002", -80.0]]
    r = import_fingerprints([f], "ujiindoorloc", tmp_path / "ds")
    assert r["fingerprints"] == 2
    train, buildings = load_training(tmp_path / "ds")
    assert buildings["0"].frame is None and buildings["0"].contains(-7605.5, 4864905.0)
    with pytest.raises(Exception, match="already is a dataset"):
        import_fingerprints([f], "ujiindoorloc", tmp_path / "ds")
    bad = tmp_path / "other.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(FingerprintFormatError, match="not UJIIndoorLoc"):
        read_ujiindoorloc(bad)
    with pytest.raises(FingerprintFormatError, match="unknown format"):
        import_fingerprints([f], "csv", tmp_path / "ds2")


def test_uji_longterm_reader(tmp_path):
    d = tmp_path / "25"
    d.mkdir()
    with gzip.open(d / "tst07rss.csv.gz", "wt") as fh:
        fh.write("100,-70,-80\n-60,100,100\n")
    (d / "tst07crd.csv").write_text("1.5,2.5,3\n4.0,5.0,5\n")
    (d / "tst07tms.csv").write_text("20180622131706280\n20180622131709792\n")
    fp, rss = read_uji_longterm(d / "tst07")
    assert fp["device_model"].unique().tolist() == ["Galaxy A5 (2017)"]
    assert fp["floor"].tolist() == [3, 5] and rss["bssid"].tolist() == ["wap002", "wap003",
                                                                          "wap001"]
    assert fp["t_ms"].iloc[0] == pytest.approx(1529673426280.0)
    with pytest.raises(FingerprintFormatError, match="no tst08rss"):
        read_uji_longterm(d / "tst08")


def test_real_public_sets_import():
    fp, rss = read_ujiindoorloc(real_data("ujiindoorloc", "trainingData.csv.gz"))
    assert len(fp) == 19_937 and fp["device_model"].nunique() == 16
    assert fp.groupby(["building_id", "floor"]).ngroups == 13
    fp2, _ = read_uji_longterm(real_data("uji_longterm", "db", "25", "trn01rss.csv.gz"))
    assert len(fp2) == 576 and set(fp2["floor"]) == {3, 5}


def test_across_time_on_real_data_the_default_beats_knn(tmp_path):
    """UJI long-term: the Galaxy S3's month-01 survey, its month-25 tests. By month 25 many of
    month 01's APs are gone and new ones appear; the censored model and the per-device transform
    keep the GP ahead of k-NN (k = 3, raw RSS, unheard -105 dBm) and of its own uncalibrated
    form."""
    db = real_data("uji_longterm", "db")
    import_fingerprints([db / "01" / "trn01"], "uji-longterm", tmp_path / "trn")
    import_fingerprints([db / "25" / f"tst{i:02d}" for i in range(1, 6)], "uji-longterm",
                        tmp_path / "tst")
    train, buildings = load_training(tmp_path / "trn")
    test, _ = load_training(tmp_path / "tst")
    gp_model = GPLocalizer().fit(train, buildings)
    p = gp_model.predict(test)
    assert p["x_m"].notna().all()
    knn = WKNNLocalizer(k=3, weights="distance", representation="raw", unheard_dbm=-105.0)
    e_knn = knn.fit(train, buildings).predict(test)["error_m"].mean()
    assert p["error_m"].mean() < 0.85 * e_knn, (p["error_m"].mean(), e_knn)
    # the GP alone: calibrated beats uncalibrated; the WKNN companion helps the calibrated GP
    # (measured: 2.48 m default, 2.50 the GP alone, 2.56 uncalibrated, k-NN 3.37)
    gp_model.wknn_weight = 0.0
    e_alone = gp_model.predict(test)["error_m"].mean()
    gp_model.calibrate = False
    e_uncal = gp_model.predict(test)["error_m"].mean()
    assert p["error_m"].mean() <= e_alone <= e_uncal, (p["error_m"].mean(), e_alone, e_uncal)


def _uji_phone_held_out(tmp_path, phone: str):
    """UJIIndoorLoc's training set imported, and ``phone``'s fingerprints with building and
    floor hidden: (data, buildings, hidden test set, true (building, floor) per row)."""
    import_fingerprints([real_data("ujiindoorloc", "trainingData.csv.gz")], "ujiindoorloc",
                        tmp_path / "uji")
    data, buildings = load_training(tmp_path / "uji")
    test = data.subset((data.meta["device_model"] == phone).to_numpy())
    truth = list(zip(test.meta["building_id"], test.meta["floor"].astype(int)))
    hidden = FingerprintSet(test.meta.assign(
        building_id=None, floor=pd.array([pd.NA] * len(test), dtype="Int32")), test.rss)
    return data, buildings, hidden, truth


@pytest.mark.slow
def test_hidden_floors_on_real_data_a_level_per_device_beats_one_level(tmp_path):
    """UJIIndoorLoc, phone 10 held out, building and floor hidden. It reports fewer of the
    mapped APs than the other 15 phones did: scored at one fixed level (and no fingerprint
    attenuation) it gets 86% of floors right, with its own level over 92%, and with its own
    level and the attenuations over 97% (measured: 85.9%, 93.4%, 98.4%)."""
    data, buildings, hidden, truth = _uji_phone_held_out(tmp_path, "phone10")
    held = (data.meta["device_model"] == "phone10").to_numpy()
    model = GPLocalizer(n_jobs=2, floor_neighbours=0).fit(data.subset(~held), buildings)
    hit = {}
    for level, att in (("device", (0.0,)), (-100.0, (0.0,)), ("device", (0.0, 3.0, 6.0))):
        model.floor_sensitivity, model.floor_attenuation_db = level, att
        p = model.predict(hidden)
        hit[level, len(att)] = np.mean([(b, f) == t for b, f, t in zip(
            p["building_id"], p["floor"], truth)])
    assert hit["device", 1] >= 0.92 and hit["device", 1] >= hit[-100.0, 1] + 0.05, hit
    assert hit["device", 3] >= 0.97 and hit["device", 3] >= hit["device", 1] + 0.03, hit


@pytest.mark.slow
def test_hidden_floors_on_real_data_neighbours_agree(tmp_path):
    """UJIIndoorLoc, phone 19 held out, building and floor hidden. Alone, many of its scans
    on building 2's floor 4 read closer to floor 3; predicted together with the scans that
    read like them (10 neighbours), more of them agree on their floor (measured: 80.0% of
    floors on their own, 82.8% together)."""
    data, buildings, hidden, truth = _uji_phone_held_out(tmp_path, "phone19")
    held = (data.meta["device_model"] == "phone19").to_numpy()
    model = GPLocalizer(n_jobs=2).fit(data.subset(~held), buildings)
    hit = {}
    for k in (0, 10):
        model.floor_neighbours = k
        p = model.predict(hidden)
        assert p["x_m"].notna().all()
        hit[k] = np.mean([(b, f) == t for b, f, t in zip(p["building_id"], p["floor"], truth)])
    assert hit[10] >= 0.82 and hit[10] >= hit[0] + 0.02, hit


def test_cli_localize_needs_one_test_file(tmp_path, capsys):
    assert main(["localize"]) == 2
    assert "give the test file: fpkit localize TEST [--train DATASET]" in capsys.readouterr().err
    assert main(["localize", "a.parquet", "--test", "b.parquet"]) == 2
    assert "give the test file once (TEST, or the older --test TEST)" in capsys.readouterr().err


def test_split_by_floor_is_subset_by_floor(demo_dataset):
    """The one-pass split the fit uses gives each floor the rows subset() gives it."""
    from fpkit.localize.data import load_training
    from fpkit.localize.floors import floor_keys
    tr, _ = load_training(demo_dataset.ds, valid_only=False)
    keys = floor_keys(tr.meta)
    keys[0] = None                                   # a fingerprint without a floor
    parts = tr.split(keys)
    assert None not in parts and len(parts) >= 8
    for key, part in parts.items():
        ref = tr.subset(np.array([k == key for k in keys]))
        pd.testing.assert_frame_equal(part.meta, ref.meta)
        pd.testing.assert_frame_equal(part.rss, ref.rss)


def test_transforms_recovered_on_a_map_surveyed_by_identity_phones():
    """The simulator's radio model surveyed by identity phones; five test phones of known
    transforms (a in [0.85, 1.15], b in [-12, 12] dB, their own thresholds), 30 fingerprints
    each. Checked against what the estimator reaches on these seeds (benchmarks/localize.py
    --parts recovery over 10 seeds: |da| mean 0.047, |d(a y + b)| at -70 dBm mean 1.4 dB),
    and calibration must beat none."""
    from fpkit.sim.fingerprints import TestPhone, calibration_survey
    da, d70, gain = [], [], []
    for seed in (0, 2):
        rng = np.random.default_rng(100 + seed)
        phones = [TestPhone(f"p{i}", float(rng.uniform(0.85, 1.15)),
                            float(rng.uniform(-12, 12)), float(rng.uniform(-92, -86)))
                  for i in range(5)]
        train, b, test = calibration_survey(seed, phones, n_test=30)
        gp = GPLocalizer().fit(train, b)
        p = gp.predict(test)
        dev = test.meta["device_model"].to_numpy()
        for ph in phones:
            g = p[(dev == ph.device_model) & p["a"].notna().to_numpy()]
            assert g["a"].nunique() == 1                          # one transform per device
            a, bb = g["a"].iloc[0], g["b"].iloc[0]
            da.append(a - ph.gain)
            d70.append((a - ph.gain) * -70 + bb - ph.offset_db)
        gain.append(gp.set_params(calibrate=False).predict(test)["error_m"].mean()
                    - p["error_m"].mean())
    da, d70 = np.abs(da), np.abs(d70)
    assert np.mean(da <= 0.05) >= 0.7 and da.max() <= 0.11
    assert np.mean(d70 <= 1.5) >= 0.8 and d70.max() <= 2.5
    assert min(gain) > 0.5                                         # metres


def test_device_loglik_is_the_censored_model_cell_by_cell():
    """The E step's likelihood against a direct sum over APs: heard readings Gaussian of
    mean a mu + b and variance k s2, missed ones the censored probability."""
    from scipy.stats import norm

    from fpkit.localize.calibration import device_loglik
    rng = np.random.default_rng(3)
    mu = rng.uniform(-95, -45, (4, 6))
    s2 = rng.uniform(25, 60, (4, 6))
    obs = rng.uniform(-90, -40, (3, 6))
    heard = rng.uniform(size=(3, 6)) < 0.6
    a, b, k, tau, eps = 1.1, -4.0, 0.7, -91.0, 0.05
    L = device_loglik(np.where(heard, obs, 0.0), heard, mu, s2, a=a, b=b, scale2=k, tau=tau,
                      miss_prob=eps)
    for i in range(3):
        for v in range(4):
            m, sd = a * mu[v] + b, np.sqrt(k * s2[v])
            want = np.where(heard[i], norm.logpdf(obs[i], m, sd),
                            np.log(eps + (1 - eps) * norm.cdf((tau - m) / sd))).sum()
            assert L[i, v] == pytest.approx(want, rel=1e-9)


@pytest.mark.parametrize("name,value", [("device_prior", "wide"), ("device_estep", "both"),
                                        ("device_temperature", 0.0),
                                        ("device_prior_sd", (0.1,)),
                                        ("device_prior_sd", (0.1, -1.0)),
                                        ("radius_disagreement", (1.0,)),
                                        ("radius_disagreement", (1.0, -2.0)),
                                        ("device_fit_min_dbm", None)])
def test_device_settings_are_checked_by_name(name, value):
    with pytest.raises(LocalizeError, match=name):
        GPLocalizer(**{name: value})._check_params()


def test_predictions_carry_error_radii_and_floor_probabilities():
    """radius50_m <= radius95_m, both at least half the grid; the floor's probability is 1
    where given and the floor posterior where predicted; on a synthetic floor the 95% radius
    covers most truths."""
    b, rss, fpset, train_xy = _floor(seed=2)
    train = fpset(train_xy, rss(train_xy), "t")
    model = GPLocalizer(grid_m=1.0, min_std_dbm=2.0).fit(train, {"B": b})
    xy = np.random.default_rng(5).uniform([2, 2], [58, 28], (60, 2))
    test = fpset(xy, rss(xy), "q")
    p = model.predict(test)
    assert (p["radius50_m"] <= p["radius95_m"]).all() and (p["radius50_m"] >= 0.5).all()
    assert (p["floor_prob"] == 1.0).all()
    assert np.mean(p["error_m"] <= p["radius95_m"]) >= 0.8
    hidden = FingerprintSet(test.meta.assign(building_id=None,
                                             floor=pd.array([pd.NA] * len(test), dtype="Int32")),
                            test.rss)
    q = model.predict(hidden)
    assert (q["floor_prob"] == 1.0).all() and (q["floor_source"] == "predicted").all()
    # two floors: the second reads the first's APs 12 dB weaker; the probability of the
    # predicted floor is the posterior's (exp of the log posterior), strictly inside (0, 1]
    b2 = Building("B", "test", (1, 2), None, b.perimeter_xy)
    upper = fpset(train_xy, rss(train_xy) - 12.0, "u", floor=2)
    both = FingerprintSet(pd.concat([train.meta, upper.meta], ignore_index=True),
                          pd.concat([train.rss, upper.rss], ignore_index=True))
    model2 = GPLocalizer(grid_m=1.0, min_std_dbm=2.0).fit(both, {"B": b2})
    q2 = model2.predict(hidden)
    keys, logpost = model2.floor_posteriors(hidden)
    assert np.allclose(q2["floor_prob"], np.exp(logpost.max(axis=1)))
    assert q2["floor_prob"].between(0.5, 1.0).all() and (q2["floor"] == 1).mean() >= 0.9
    w = WKNNLocalizer().fit(train, {"B": b}).predict(test)
    assert w["radius95_m"].isna().all() and (w["floor_prob"] == 1.0).all()
    assert list(w.columns) == list(p.columns)

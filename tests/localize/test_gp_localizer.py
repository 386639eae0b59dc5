"""The GP localizer end to end on synthetic floors: calibration, estimates, floors, the
blend with a WKNN, error radii, the settings' checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from fpkit.buildings import Building
from fpkit.localize import (
    BlendLocalizer,
    Calibration,
    EstimateSettings,
    FingerprintSet,
    FloorSettings,
    GPLocalizer,
    LocalizeError,
    MapSettings,
    ObservationModel,
    WKNNLocalizer,
)
from fpkit.localize.calibration import (
    fit_sensitivity,
    loglik_fixed,
    unheard_logprob,
)
from fpkit.localize.floors import smooth_floor_posteriors
from fpkit.localize.wknn import REPRESENTATIONS, represent
from tests.localize.synthetic import synthetic_floor as _floor


def _gp(grid_m: float = 1.0, min_std_dbm: float | None = None, **groups) -> GPLocalizer:
    """A GP on a ``grid_m`` grid (and the map's noise floored at ``min_std_dbm``)."""
    obs = {} if min_std_dbm is None else {"observation": ObservationModel(min_std_dbm=min_std_dbm)}
    return GPLocalizer(map=MapSettings(grid_m=grid_m), **obs, **groups)


# ------------------------------------------------------------------ a synthetic floor
def test_calibration_recovers_a_known_device_and_the_position():
    """A device reading 0.9 y - 12 dBm. Over the readings' range a and b trade off against
    each other, so what must be recovered is the transform itself (within 2 dB where the
    readings are) and the positions."""
    b, rss, fpset, train_xy = _floor()
    train = fpset(train_xy, rss(train_xy), "t")
    model = _gp(1.0, 2.0).fit(train, {"B": b})
    test_xy = train_xy[::7] + 0.5                      # on reference points (grid centres)
    test = fpset(test_xy, rss(test_xy, a=0.9, bb=-12.0, noise=0.5), "q", device="other")
    p = model.predict(test)
    assert p["reason"].isna().all()
    for y in (-80.0, -65.0, -50.0):
        est = np.median(p["a"] * y + p["b"])
        assert est == pytest.approx(0.9 * y - 12, abs=2.0), y
    assert p["error_m"].mean() < 2.0
    model.calibrated(False)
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
    model = _gp(1.0, 2.0, calibration=Calibration(estep=estep)).fit(train, {"B": b})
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
    for mode in ("device", "fingerprint", "none"):
        model.calibrated(True, mode)
        errs[mode] = model.predict(test)["error_m"].mean()
    model.calibrated(False)
    assert model.calibration.mode == "none"
    assert model.predict(test)["error_m"].mean() == errs["none"]
    assert errs["device"] < 2.0 and errs["fingerprint"] < 2.5, errs
    assert errs["none"] > 2 * errs["device"], errs
    with pytest.raises(LocalizeError, match="Calibration.mode must be one of"):
        model.calibrated(True, "neither")


def test_device_transforms_are_the_same_however_the_floors_are_chunked(monkeypatch):
    """The EM's floor work runs in chunks (one here, twice the workers on a cluster), each
    chunk keeping its state in its process between steps: three floors in one chunk or in
    three give the same transforms and predictions, bit for bit, and no state is left."""
    from fpkit.engine import LocalEngine
    from fpkit.localize import device_calibration as dc

    class Wide(LocalEngine):          # a local engine that says it has three workers
        workers = 3
    b, rss, fpset, train_xy = _floor(seed=1)
    sets, tests = [], []
    for f in (1, 2, 3):
        t = fpset(train_xy, rss(train_xy, bb=f), f"t{f}")
        t.meta["floor"] = pd.array([f] * len(t), dtype="Int32")
        sets.append(t)
        q = fpset(train_xy[::4] + 0.5, rss(train_xy[::4] + 0.5, a=0.9, bb=-8.0 + f), f"q{f}",
                  device="one" if f < 3 else "two")
        q.meta["floor"] = pd.array([f] * len(q), dtype="Int32")
        tests.append(q)
    join = lambda xs: FingerprintSet(pd.concat([x.meta for x in xs], ignore_index=True),  # noqa: E731
                                     pd.concat([x.rss for x in xs], ignore_index=True))
    b3 = dataclasses.replace(b, floors=(1, 2, 3))
    model = _gp(1.0, 2.0).fit(join(sets), {"B": b3})
    test = join(tests)
    chunks = []
    real = dc._chunks
    monkeypatch.setattr(dc, "_chunks", lambda *a, **k: chunks.append(real(*a, **k))
                        or chunks[-1])
    here = model.predict(test)
    spread = model.predict(test, engine=Wide())
    assert [len(c) for c in chunks] == [1, 3]
    pd.testing.assert_frame_equal(here, spread, check_exact=True)
    assert here.groupby(test.meta["device_model"].to_numpy())["a"].nunique().tolist() == [1, 1]
    assert dc._STATES == {}


def test_posterior_mean_and_map_estimates():
    b, rss, fpset, train_xy = _floor(seed=2)
    train = fpset(train_xy, rss(train_xy), "t")
    xy = train_xy[::4] + 1.0
    test = fpset(xy, rss(xy, noise=1.0), "q")
    mean = _gp(1.0).fit(train, {"B": b})
    pm = mean.predict(test)
    mean.estimate = EstimateSettings(kind="map")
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
    mean.calibrated(False)
    pmap = mean.predict(test)
    mean.estimate = EstimateSettings(kind="mean", temperature=1e-6)
    np.testing.assert_allclose(mean.predict(test)[["x_m", "y_m"]].to_numpy(),
                               pmap[["x_m", "y_m"]].to_numpy(), atol=1e-6)


def test_fingerprint_at_a_reference_point_is_located_there():
    b, rss, fpset, train_xy = _floor(seed=3)
    train = fpset(train_xy, rss(train_xy, noise=0.0), "t")
    model = GPLocalizer(map=MapSettings(grid_m=2.0, support_m=None),
                        calibration=Calibration(mode="none"),
                        estimate=EstimateSettings(kind="map")).fit(train, {"B": b})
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


def test_the_blend_moves_the_gp_towards_its_wknn():
    """BlendLocalizer's estimate is 0.8 x the GP's + 0.2 x a WKNN's, located on the same
    floor: the WKNN is the tuned WKNNLocalizer of the same training fingerprints (same
    settings, same positions); the GP's side is the GP fitted alone; ``weight=0`` is the GP
    alone and fits no WKNN; the weight and radius factors are checked."""
    b, rss, fpset, train_xy = _floor(seed=6)
    rng = np.random.default_rng(0)
    train_xy = np.vstack([train_xy, train_xy + rng.normal(0, 0.5, train_xy.shape)])
    train = fpset(train_xy, rss(train_xy), "t")
    xy = train_xy[::7] + 1.0
    test = fpset(xy, rss(xy, a=0.9, bb=-4), "q")
    model = BlendLocalizer(_gp(2.0)).fit(train, {"B": b})
    assert model.weight == 0.2
    assert not hasattr(model.gp, "floors_")            # the given GP is cloned, not fitted
    alone = BlendLocalizer(_gp(2.0), weight=0.0).fit(train, {"B": b})
    assert alone.wknn_ is None
    alone.weight = 0.2                   # no WKNN to blend with: said, not ignored
    with pytest.raises(LocalizeError, match="fitted without a WKNN companion"):
        alone.predict(test)
    alone.weight = 0.0
    wk = WKNNLocalizer().fit(train, {"B": b})
    c = model.wknn_
    assert (c.k_, c.weights_, c.representation_, c.unheard_dbm_) == \
        (wk.k_, wk.weights_, wk.representation_, wk.unheard_dbm_)
    assert c.cv_error_ == pytest.approx(wk.cv_error_)
    gp = _gp(2.0).fit(train, {"B": b})
    p, g, w = model.predict(test), gp.predict(test), wk.predict(test)
    pd.testing.assert_frame_equal(alone.predict(test), g)
    np.testing.assert_allclose(p[["x_m", "y_m"]].to_numpy(),
                               0.8 * g[["x_m", "y_m"]].to_numpy()
                               + 0.2 * w[["x_m", "y_m"]].to_numpy(), atol=1e-9)
    pd.testing.assert_frame_equal(p[["a", "b", "loglik", "floor", "floor_prob"]],
                                  g[["a", "b", "loglik", "floor", "floor_prob"]])
    # the radii widen with the two estimates' distance: never narrower than at factors 0
    model.radius_factors = (0.0, 0.0)
    narrow = model.predict(test)
    assert (p["radius95_m"] >= narrow["radius95_m"] - 1e-9).all()
    assert (p["radius95_m"] > narrow["radius95_m"]).any()
    model.radius_factors = (0.5, 2.5)
    model.weight = 0.0
    pd.testing.assert_frame_equal(model.predict(test), g)
    assert model.describe() == "gp, calibrated per device"
    model.weight = 0.2
    assert model.describe() == "gp, calibrated per device, 0.2 WKNN companion"
    for name, bad in (("weight", -0.1), ("weight", 1.5), ("weight", "half"),
                      ("radius_factors", (1.0,)), ("radius_factors", (1.0, -2.0))):
        with pytest.raises(LocalizeError, match=name):
            BlendLocalizer(**{name: bad}).fit(train, {"B": b})


def test_unknown_floor_and_no_common_ap_get_a_reason_and_the_rest_are_located():
    b, rss, fpset, train_xy = _floor()
    model = _gp(2.0).fit(fpset(train_xy, rss(train_xy), "t"), {"B": b})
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
    for loc in (model, BlendLocalizer(_gp(2.0)).fit(fpset(train_xy, rss(train_xy), "t"),
                                                    {"B": b}),
                WKNNLocalizer(k=2, weights="uniform").fit(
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
    for loc in (GPLocalizer(map=MapSettings(grid_m=2.0, min_heard=3)).fit(train, {"B": b}),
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
    model = _gp(2.0).fit(fpset(train_xy, rss(train_xy), "t"), {"B": b})
    xy = train_xy[::3] + 1.0
    deaf = rss(xy)
    deaf[deaf < -70] = np.nan
    parts = [fpset(xy, rss(xy), "k", device="keen"), fpset(xy, deaf, "d", device="deaf"),
             fpset(xy, rss(xy), "n", device=None)]
    test = FingerprintSet(pd.concat([p.meta for p in parts], ignore_index=True),
                          pd.concat([p.rss for p in parts]))
    with caplog.at_level(logging.INFO, logger="fpkit.localize.floor_posterior"):
        _, scores = model.floor_scores(test)
    level = {m.group(1): float(m.group(2)) for m in (
        re.search(r"device (\w+): floor-score censoring level (\S+) dBm", r.getMessage())
        for r in caplog.records) if m}
    assert set(level) == {"keen", "deaf"} and level["deaf"] >= level["keen"] + 5
    n = len(xy)
    for i, tau in enumerate([level["keen"], level["deaf"], model.observation.sensitivity_dbm]):
        model.floor = FloorSettings(sensitivity=tau)
        np.testing.assert_allclose(scores[i * n:(i + 1) * n], model.floor_scores(parts[i])[1],
                                   rtol=1e-5)
    with pytest.raises(LocalizeError, match="FloorSettings.sensitivity"):
        FloorSettings(sensitivity="loud")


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
    return _gp(2.0).fit(train, {"B": b}), rss, fpset, train_xy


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
    model.floor = model.floor.replace(sensitivity=-100.0)   # the device's own: next test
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
    assert model.floor.attenuation_db == (0.0, 3.0, 6.0)
    deltas = np.array([0.0, 3.0, 6.0])
    prior = np.exp(-0.5 * (deltas / model.floor.attenuation_sd_db) ** 2)
    per_delta = []
    for delta, w in zip(deltas, prior / prior.sum()):
        # attenuated by delta: the map reads delta above the phone, and the phone's level
        # (-100) is -100 + delta on the map's scale
        ll = loglik_fixed(np.where(h, o + delta, -100.0), mu, s2, a=1.0, b=0.0, heard=h,
                          unheard_logp=unheard_logprob(mu, s2, sensitivity_dbm=-100 + delta))
        per_delta.append(np.log(w) + logsumexp(ll, axis=1) - np.log(len(mu)))
    np.testing.assert_allclose(scores[:, 0], logsumexp(per_delta, axis=0), rtol=1e-4)
    was = model.floor
    model.floor = was.replace(attenuation_db=[0.0])         # any sequence: kept as a tuple
    assert model.floor.attenuation_db == (0.0,)
    np.testing.assert_allclose(model.floor_scores(test)[1][:, 0], per_delta[0] - np.log(
        prior[0] / prior.sum()), rtol=1e-4)
    for bad in ((), ("3 dB",), (np.nan,)):
        with pytest.raises(LocalizeError, match="FloorSettings.attenuation_db"):
            was.replace(attenuation_db=bad)
    with pytest.raises(LocalizeError, match="FloorSettings.attenuation_sd_db"):
        was.replace(attenuation_sd_db=0.0)
    model.floor = was.replace(method="knn")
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
            temperature=model.estimate.temperature))
    assert not np.allclose(post, smooth_floor_posteriors(scores, X, k=10, temperature=3.0))
    assert (post.argmax(axis=1) == 1).all()
    assert (model.predict(test)["floor"] == 2).all()
    model.floor = model.floor.replace(neighbours=0)
    np.testing.assert_allclose(model.floor_posteriors(test)[1],
                               log_softmax(scores / model.estimate.temperature, axis=1))
    for name, bad in (("neighbours", -1), ("neighbours", 2.5), ("neighbours", True),
                      ("coupling", -1.0), ("neighbour_scale_db", 0.0)):
        with pytest.raises(LocalizeError, match=f"FloorSettings.{name} "):
            FloorSettings(**{name: bad})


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
        gp = BlendLocalizer().fit(train, b)
        p = gp.predict(test)
        dev = test.meta["device_model"].to_numpy()
        for ph in phones:
            g = p[(dev == ph.device_model) & p["a"].notna().to_numpy()]
            assert g["a"].nunique() == 1                          # one transform per device
            a, bb = g["a"].iloc[0], g["b"].iloc[0]
            da.append(a - ph.gain)
            d70.append((a - ph.gain) * -70 + bb - ph.offset_db)
        gain.append(gp.calibrated(False).predict(test)["error_m"].mean()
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


@pytest.mark.parametrize("group,name,value", [
    (Calibration, "prior", "wide"), (Calibration, "estep", "both"),
    (Calibration, "temperature", 0.0), (Calibration, "prior_sd", (0.1,)),
    (Calibration, "prior_sd", (0.1, -1.0)), (Calibration, "fit_min_dbm", None),
    (Calibration, "a_bounds", (1.2, 0.8)), (Calibration, "iters", 0),
    (ObservationModel, "miss_prob", 0.0), (ObservationModel, "unheard", "zero"),
    (MapSettings, "kernel", "gaussian"), (MapSettings, "support_m", -1.0),
    (MapSettings, "refine", "yes"), (EstimateSettings, "temperature", -3.0)])
def test_each_setting_is_checked_with_its_group_and_name(group, name, value):
    with pytest.raises(LocalizeError, match=f"^{group.__name__}.{name} must "):
        group(**{name: value})


def test_the_localizer_takes_its_groups_by_keyword_and_checks_their_type():
    with pytest.raises(TypeError):
        GPLocalizer(MapSettings())                        # keyword-only
    b, rss, fpset, train_xy = _floor(seed=3)
    train = fpset(train_xy, rss(train_xy), "t")
    for params, says in (({"observation": {"miss_prob": 0.1}}, "observation must be an "
                          "ObservationModel"), ({"n_jobs": 0}, "n_jobs must be"),
                         ({"seed": -1}, "seed must be")):
        with pytest.raises(LocalizeError, match=says):
            GPLocalizer(**params).fit(train, {"B": b})
    # scikit-learn conventions: the groups are parameters, a clone has equal ones
    from sklearn.base import clone
    g = GPLocalizer(calibration=Calibration(mode="fingerprint"), seed=4)
    assert clone(g).get_params() == g.get_params()
    assert BlendLocalizer(g).get_params()["gp__calibration"].mode == "fingerprint"
    assert repr(g) == "GPLocalizer(calibration=Calibration(mode='fingerprint'), seed=4)"


def test_predictions_carry_error_radii_and_floor_probabilities():
    """radius50_m <= radius95_m, both at least half the grid; the floor's probability is 1
    where given and the floor posterior where predicted; on a synthetic floor the 95% radius
    covers most truths."""
    b, rss, fpset, train_xy = _floor(seed=2)
    train = fpset(train_xy, rss(train_xy), "t")
    model = _gp(1.0, 2.0).fit(train, {"B": b})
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
    model2 = _gp(1.0, 2.0).fit(both, {"B": b2})
    q2 = model2.predict(hidden)
    keys, logpost = model2.floor_posteriors(hidden)
    assert np.allclose(q2["floor_prob"], np.exp(logpost.max(axis=1)))
    assert q2["floor_prob"].between(0.5, 1.0).all() and (q2["floor"] == 1).mean() >= 0.9
    w = WKNNLocalizer().fit(train, {"B": b}).predict(test)
    assert w["radius95_m"].isna().all() and (w["floor_prob"] == 1.0).all()
    assert list(w.columns) == list(p.columns)


def test_the_settings_page_is_the_code_s():
    """docs/localize-settings.md is generated from the settings' declarations; regenerate it
    with ``python -c "from fpkit.localize.gp_localizer import settings_doc;
    open('docs/localize-settings.md', 'w').write(settings_doc())"``."""
    from pathlib import Path

    from fpkit.localize.gp_localizer import settings_doc
    page = Path(__file__).resolve().parents[2] / "docs" / "localize-settings.md"
    assert page.read_text() == settings_doc()
    for group in (MapSettings, ObservationModel, Calibration, FloorSettings, EstimateSettings):
        assert f"={group.__name__}(...)" in page.read_text()

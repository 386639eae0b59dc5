"""Localization on real data and its speed.

Parts (``--parts``, default all):

``demo``
    The bundled simulated campaign (``datasets/demo-campaign``): train on its valid
    fingerprints, test its ``test.parquet`` (three phones that took no part in the survey).
``mdcc``
    The real campaign (``../shared/data/mdcc``, ingested and processed with
    ``datasets/mdcc-campaign.toml``): per floor with 20+ valid point fingerprints from 2+
    devices, leave one device out: test on its valid point fingerprints, train on everything
    valid (point and path) from the other devices of that floor. Also the issue's reference:
    WKNN (k = 3, -100 dBm) on point fingerprints only. Then floors hidden: each device's valid
    point fingerprints against a model of the whole campus fitted on the other devices'.
``uji``
    UJIIndoorLoc training set: leave one phone out (train on the other 15 phones), per
    building/floor as given, plus the floor rules' hit rates with building and floor hidden (the
    GP's floor posteriors with and without the neighbour consensus, its floor scores at a
    level per device with and without fingerprint attenuations, at one level, and the k-NN
    vote).
    Errors in the data set's Web-Mercator metres (about 1.3x ground metres).
``ujilt``
    UJI long-term (the months in ``../shared``, 01 and 25): within a month (train the Galaxy
    S3's trn01, test its tst01-05), the Galaxy A5's tst06-10 of month 25 against the S3's map,
    and across time (month 01's map, month 25's tests); each also with the floor hidden.
``speed``
    One synthetic floor (200 APs, 2,000 reference points): prediction throughput with
    calibration on one core against a straightforward implementation (scikit-learn
    ``GaussianProcessRegressor`` per AP, ``scipy.optimize.minimize`` per reference point for
    (a, b)) in the same run; and the fit time of all UJIIndoorLoc floors.

``sparse``
    UJIIndoorLoc leave one phone out with 15% of the training fingerprints kept (a sparse,
    crowdsourced survey).
``recovery``
    Device transforms recovered on the simulator: a floor surveyed by identity phones, test
    phones of known transforms (:func:`fpkit.sim.fingerprints.calibration_survey`).

Every split also runs scikit-learn's ``ExtraTreesRegressor`` (200 trees, per floor) and prints
the default's error-radius coverage.

Usage: ``python benchmarks/localize.py [--parts recovery,demo,mdcc,uji,sparse,ujilt,speed]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from fpkit.localize import (  # noqa: E402
    BlendLocalizer,
    GPLocalizer,
    MapSettings,
    WKNNLocalizer,
    load_training,
)
from fpkit.localize.evaluate import summarize  # noqa: E402

SHARED = Path(os.environ.get("FPKIT_SHARED_DATA", ROOT.parent / "shared" / "data"))
METHODS = ("GP (default: censored, per-device calibration, 0.2 WKNN companion)",
           "GP alone (blend weight 0)", "GP, per-fingerprint calibration",
           "GP uncalibrated", "GP uncalibrated, alone", "GP, thesis observation model (fill, MAP)",
           "WKNN (tuned)", "WKNN k=3 (untuned)", "ExtraTrees (200 trees, per floor)")
COVERAGE: dict[str, list] = {}      # split -> [(errors, radius50, radius95)] of the default


def extra_trees(train, test, seed: int = 0) -> np.ndarray:
    """What a data scientist tries first: scikit-learn's ``ExtraTreesRegressor`` (200 trees) of
    (x, y) on the RSS (dB above -105 dBm, unheard 0), one per floor of the training data, the
    test fingerprint's floor as given. Errors, m (NaN where the floor has no training data)."""
    from sklearn.ensemble import ExtraTreesRegressor

    from fpkit.localize.floors import floor_keys
    err = np.full(len(test), np.nan)
    tk, qk = floor_keys(train.meta), floor_keys(test.meta)
    tparts, qparts = train.split(tk), test.split(qk)
    rows = {}
    for i, k in enumerate(qk):
        rows.setdefault(k, []).append(i)
    for key, q in qparts.items():
        if key not in tparts or len(tparts[key]) < 2:
            continue
        t = tparts[key]
        aps = sorted(set(t.rss["bssid"]))
        X = np.nan_to_num(t.matrix(aps, np.nan) + 105.0, nan=0.0).clip(min=0.0)
        Xq = np.nan_to_num(q.matrix(aps, np.nan) + 105.0, nan=0.0).clip(min=0.0)
        m = ExtraTreesRegressor(n_estimators=200, random_state=seed, n_jobs=2).fit(
            X, t.meta[["x_m", "y_m"]].to_numpy(float))
        xy = m.predict(Xq)
        truth = q.meta[["x_m", "y_m"]].to_numpy(float)
        err[rows[key]] = np.hypot(*(xy - truth).T)
    return err


def run_methods(train, buildings, test, models: dict | None = None
                ) -> dict[str, tuple[np.ndarray, float]]:
    """Errors and times of every method; ``models`` (if given) receives the fitted ones."""
    out = {}
    t0 = time.perf_counter()
    blend = BlendLocalizer().fit(train, buildings)
    gp = blend.gp_
    t_fit = time.perf_counter() - t0
    # the prediction-time settings the variants change, at their defaults
    obs, cal, est = gp.observation, gp.calibration, gp.estimate
    for name, weight, change in (
            (METHODS[0], 0.2, {}), (METHODS[1], 0.0, {}),
            (METHODS[2], 0.2, {"calibration": cal.replace(mode="fingerprint")}),
            (METHODS[3], 0.2, {"calibration": cal.replace(mode="none")}),
            (METHODS[4], 0.0, {"calibration": cal.replace(mode="none")}),
            (METHODS[5], 0.0, {"observation": obs.replace(unheard="fill"),
                               "estimate": est.replace(kind="map"),
                               "calibration": cal.replace(mode="fingerprint")})):
        gp.set_params(**{"observation": obs, "calibration": cal, "estimate": est, **change})
        blend.weight = weight
        t1 = time.perf_counter()
        pred = blend.predict(test)
        out[name] = (pred["error_m"].to_numpy(), t_fit + time.perf_counter() - t1)
        if name == METHODS[0]:
            out["_coverage"] = pred[["error_m", "radius50_m", "radius95_m"]].to_numpy()
            out["_transforms"] = pred.assign(device_model=test.meta["device_model"].to_numpy()
                                             if "device_model" in test.meta else None)
    gp.set_params(observation=obs, calibration=cal, estimate=est)
    blend.weight = 0.2
    t3 = time.perf_counter()
    wk = WKNNLocalizer().fit(train, buildings)
    out["WKNN (tuned)"] = (wk.predict(test)["error_m"].to_numpy(), time.perf_counter() - t3)
    print(f"    tuned WKNN chose {wk.representation_}, k = {wk.k_}, {wk.weights_}, unheard "
          f"{wk.unheard_dbm_:g} dBm "
          f"(cross-validated {wk.cv_error_:.2f} m)", flush=True)
    t4 = time.perf_counter()
    k3 = WKNNLocalizer(k=3, weights="distance", representation="raw", unheard_dbm=-105.0).fit(
        train, buildings)
    out["WKNN k=3 (untuned)"] = (k3.predict(test)["error_m"].to_numpy(),
                                 time.perf_counter() - t4)
    t5 = time.perf_counter()
    out["ExtraTrees (200 trees, per floor)"] = (extra_trees(train, test),
                                               time.perf_counter() - t5)
    if models is not None:
        models.update(gp=gp, blend=blend, wknn=wk)
    return out


def table(results: dict[str, list], title: str, extra: dict | None = None) -> None:
    cov = results.pop("_coverage", None)
    results.pop("_transforms", None)
    print(f"\n### {title}\n")
    print("| method | n | mean m | median m | 80th pct m | time s |")
    print("|---|---|---|---|---|---|")
    for name, parts in {**results, **(extra or {})}.items():
        e = np.concatenate([p[0] for p in parts])
        s = summarize(e)
        print(f"| {name} | {s['n']} | {s['mean_m']:.2f} | {s['median_m']:.2f} | "
              f"{s['p80_m']:.2f} | {sum(p[1] for p in parts):.1f} |")
    if cov is not None:
        c = np.concatenate(cov) if isinstance(cov, list) else cov
        c = c[np.isfinite(c[:, 0])]
        COVERAGE[title] = c
        print(f"\nDefault's error radii: the truth within radius50_m for "
              f"{np.mean(c[:, 0] <= c[:, 1]):.3f}, within radius95_m for "
              f"{np.mean(c[:, 0] <= c[:, 2]):.3f} of {len(c)} fingerprints"
              f" (median radius95_m {np.median(c[:, 2]):.1f} m)")


def gather(results: dict, r: dict) -> None:
    """Append one fold's :func:`run_methods` output to ``results`` (lists per method)."""
    for k, v in r.items():
        results.setdefault(k, []).append(v)


# floor-score settings compared with the building and floor hidden: (level, attenuations,
# neighbours in the consensus)
FLOOR_LEVELS = {"GP likelihood, level per device, attenuations 0/3/6 dB, 10 neighbours "
                "(default)": ("device", (0.0, 3.0, 6.0), 10),
                "GP likelihood, level per device, attenuations 0/3/6 dB, each on its own":
                ("device", (0.0, 3.0, 6.0), 0),
                "GP likelihood, level per device, no attenuation, each on its own":
                ("device", (0.0,), 0),
                "GP likelihood, one level (-100 dBm), no attenuation, each on its own":
                (-100.0, (0.0,), 0)}


def hidden_predictions(gp: GPLocalizer, test) -> dict:
    """``gp``'s predictions of ``test`` with its building and floor hidden, with each
    floor-score setting of :data:`FLOOR_LEVELS` (the model is left as it was)."""
    import pandas as pd

    from fpkit.localize import FingerprintSet
    hidden = FingerprintSet(test.meta.assign(
        building_id=None, floor=pd.array([pd.NA] * len(test), dtype="Int32")), test.rss)
    out = {}
    was = gp.floor
    for name, (level, att, k) in FLOOR_LEVELS.items():
        gp.floor = was.replace(sensitivity=level, attenuation_db=att, neighbours=k)
        out[name] = gp.predict(hidden)
    gp.floor = was
    return out


def floor_hits(pred, test) -> np.ndarray:
    """Whether each predicted (building, floor) is the test fingerprint's."""
    truth = zip(test.meta["building_id"], test.meta["floor"].astype(int))
    return np.array([(b, f) == t for b, f, t in zip(pred["building_id"], pred["floor"], truth)])


def hidden_floors(gp: GPLocalizer, test) -> dict[str, np.ndarray]:
    """Building+floor hits of :func:`hidden_predictions`."""
    return {k: floor_hits(p, test) for k, p in hidden_predictions(gp, test).items()}


def part_demo() -> None:
    from fpkit.io import ingest
    from fpkit.localize import read_test
    from fpkit.processing import process
    demo = ROOT / "datasets" / "demo-campaign"
    with tempfile.TemporaryDirectory() as tmp:
        ds = Path(tmp) / "ds"
        ingest([demo / "uploads"], ds, site=demo / "site.geojson",
               config=demo / "campaign.toml", progress=False)
        process(ds, progress=False)
        train, buildings = load_training(ds)
    test = read_test(demo / "test.parquet", buildings)
    r = run_methods(train, buildings, test)
    import pandas as pd
    truth = pd.read_parquet(demo / "truth" / "test_phones.parquet").set_index("device_model")
    print("\nDemo test phones: fitted transform against the simulator's truth\n")
    print("| phone | true (a, b) | fitted (a, b) | da | d(a y + b) at -70 dBm |")
    print("|---|---|---|---|---|")
    for dev, g in r["_transforms"].dropna(subset=["a"]).groupby("device_model"):
        a, b = g["a"].iloc[0], g["b"].iloc[0]
        ta, tb = truth.loc[dev, "gain_a"], truth.loc[dev, "offset_b_db"]
        print(f"| {dev} | ({ta:.3f}, {tb:+.1f} dB) | ({a:.3f}, {b:+.1f} dB) | {a - ta:+.3f} | "
              f"{(a - ta) * -70 + b - tb:+.2f} dB |")
    table({k: [v] for k, v in r.items()}, "Demo campaign (simulated): train on its valid "
          "fingerprints, test test.parquet (three phones not in the survey)")


def part_mdcc() -> None:
    from fpkit.io import ingest
    from fpkit.processing import process
    with tempfile.TemporaryDirectory() as tmp:
        ds = Path(tmp) / "ds"
        ingest([SHARED / "mdcc" / "FpData"], ds, site=SHARED / "mdcc" / "building_dict.json",
               config=ROOT / "datasets" / "mdcc-campaign.toml", progress=False)
        process(ds, progress=False)
        train, buildings = load_training(ds)
        from fpkit.io import read_table
        fp = read_table(ds, "fingerprints").set_index("fp_id")
    mode = train.meta["fp_id"].map(fp["mode"])
    res = {m: [] for m in METHODS}
    ref = []
    per_floor = []
    for (b, f), g in train.meta[mode == "point"].groupby(["building_id", "floor"]):
        if len(g) < 20 or g["device_model"].nunique() < 2:
            continue
        floor_sel = (train.meta["building_id"] == b) & (train.meta["floor"] == f)
        for dev in sorted(g["device_model"].dropna().unique()):
            te = floor_sel & (mode == "point") & (train.meta["device_model"] == dev)
            tr = floor_sel & (train.meta["device_model"] != dev)
            if te.sum() == 0 or tr.sum() < 10:
                continue
            r = run_methods(train.subset(tr), buildings, train.subset(te))
            gather(res, r)
            t0 = time.perf_counter()
            w = WKNNLocalizer(k=3, weights="distance").fit(
                train.subset(tr & (mode == "point")), buildings)
            ref.append((w.predict(train.subset(te))["error_m"].to_numpy(),
                        time.perf_counter() - t0))
            per_floor.append((f"{b}/{f}", dev, int(te.sum()),
                              *(np.nanmean(r[m][0]) for m in METHODS)))
    n_floors = len({p[0] for p in per_floor})
    table(res, f"Real campaign (mdcc): leave one device out on {n_floors} floors, "
               f"{len(per_floor)} folds", {"WKNN k=3, point fingerprints only": ref})
    print("\n| floor | held-out device | test fps | " + " | ".join(METHODS) + " |")
    print("|---|---|---|" + "---|" * len(METHODS))
    for row in per_floor:
        print(f"| {row[0]} | {row[1]} | {row[2]} | " + " | ".join(f"{v:.1f}" for v in row[3:])
              + " |")
    # floors hidden: each device's valid point fingerprints against the whole campus's model of
    # the other devices' valid fingerprints
    hits: dict[str, list] = {k: [] for k in FLOOR_LEVELS}
    reachable = []              # the true floor was surveyed by another device
    devices = 0
    for dev in sorted(train.meta["device_model"].dropna().unique()):
        mine = (train.meta["device_model"] == dev).to_numpy()
        te = mine & (mode == "point").to_numpy()
        if te.sum() < 5:
            continue
        devices += 1
        gp = GPLocalizer().fit(train.subset(~mine), buildings)
        test = train.subset(te)
        reachable.append(np.array([(b, int(f)) in gp.floors_ for b, f in
                                   zip(test.meta["building_id"], test.meta["floor"])]))
        for k, v in hidden_floors(gp, test).items():
            hits[k].append(v)
    reach = np.concatenate(reachable)
    print(f"\nFloors hidden, leave one device out over the campus ({devices} devices with 5+ "
          f"valid point fingerprints); {reach.sum()} of {len(reach)} test fingerprints "
          f"({reach.mean():.4f}) are on a floor another device surveyed (the hit rate's "
          f"ceiling):\n")
    print("| floor rule | test fps | building+floor hit | hit where reachable |")
    print("|---|---|---|---|")
    for k, v in hits.items():
        h = np.concatenate(v)
        print(f"| {k} | {len(h)} | {h.mean():.4f} | {h[reach].mean():.4f} |")


def part_uji() -> None:
    from fpkit.importers.fingerprint_sets import import_fingerprints
    with tempfile.TemporaryDirectory() as tmp:
        import_fingerprints([SHARED / "ujiindoorloc" / "trainingData.csv.gz"], "ujiindoorloc",
                            Path(tmp) / "uji")
        train, buildings = load_training(Path(tmp) / "uji")
    res = {m: [] for m in METHODS}
    floors = {"k-NN vote (k = 3)": [], **{k: [] for k in FLOOR_LEVELS}}
    buildings_hit = {k: [] for k in floors}
    hidden_err = []
    for ph in sorted(train.meta["device_model"].unique()):
        te = (train.meta["device_model"] == ph).to_numpy()
        test = train.subset(te)
        models: dict = {}
        r = run_methods(train.subset(~te), buildings, test, models)
        gather(res, r)
        truth = list(zip(test.meta["building_id"], test.meta["floor"].astype(int)))
        gp = models["gp"]
        hidden = hidden_predictions(gp, test)
        for name, pred in (("k-NN vote (k = 3)", gp.floor_classifier_.predict(test)),
                           *((k, list(zip(p["building_id"], p["floor"])))
                             for k, p in hidden.items())):
            floors[name] += [p == t for p, t in zip(pred, truth)]
            buildings_hit[name] += [p[0] == t[0] for p, t in zip(pred, truth)]
        ph_pred = hidden[next(iter(FLOOR_LEVELS))]            # the default
        right = floor_hits(ph_pred, test)
        hidden_err.append(np.where(right, np.hypot(ph_pred["x_m"] - test.meta["x_m"],
                                                   ph_pred["y_m"] - test.meta["y_m"]), np.nan))
        print(f"  {ph}: {te.sum()} fps, " + ", ".join(
            f"{k} {np.nanmean(v[0]):.2f}" for k, v in r.items() if not k.startswith("_"))
            + f"; floor hit, hidden: {right.mean():.3f}", flush=True)
    table(res, "UJIIndoorLoc training set: leave one phone out (16 folds), building and floor "
               "given, Web-Mercator m")
    print("\nBuilding and floor hidden (same folds):\n")
    print("| floor classifier | building hit | building+floor hit |")
    print("|---|---|---|")
    for name in floors:
        print(f"| {name} | {np.mean(buildings_hit[name]):.4f} | {np.mean(floors[name]):.4f} |")
    e = np.concatenate(hidden_err)
    print(f"\nGP default with building and floor hidden: {np.isfinite(e).sum()} fingerprints on "
          f"the right floor, mean error there {np.nanmean(e):.2f} m")


def transforms_vs_true_positions(gp: GPLocalizer, test, pred, title: str) -> None:
    """The fitted transform of each device against the same estimator given the true
    positions (its E step replaced by the reference point nearest the truth): what the data
    say of the device's transform, locations aside."""
    from fpkit.localize.calibration import TransformEvidence, fit_device_transform
    from fpkit.localize.floors import floor_keys
    keys = floor_keys(test.meta)
    dev = test.meta["device_model"].to_numpy()
    for d in np.unique(dev):
        ev = TransformEvidence()
        low = np.inf
        for key in sorted({k for k in keys if k in gp.floors_}):
            sel = (dev == d) & np.array([k == key for k in keys])
            if not sel.any():
                continue
            fm = gp.floors_[key]
            sub = test.subset(sel)
            obs = sub.matrix(fm.bssids, np.nan)
            heard = np.isfinite(obs)
            low = min(low, np.nanmin(np.where(heard, obs, np.nan)))
            t = gp.map_terms()[key]
            mu, s2, transform = t.mu, t.s2, t.transform
            xy = sub.meta[["x_m", "y_m"]].to_numpy(float)
            nn = np.argmin(((fm.grid_xy[None] - xy[:, None]) ** 2).sum(-1), axis=1)
            post = np.zeros((len(xy), len(fm.grid_xy)))
            post[np.arange(len(xy)), nn] = 1.0
            cells = mu > gp.calibration.fit_min_dbm
            ev.add(post, obs, heard, mu, s2, cells if transform is None else cells & transform)
        a0, b0, *_ = fit_device_transform(ev, tau=low - 0.5, miss_prob=gp.observation.miss_prob,
                                         prior=None, a_bounds=gp.calibration.a_bounds,
                                         b_bounds=gp.calibration.b_bounds)
        g = pred[pred["device_model"] == d].dropna(subset=["a"])
        a, b = g["a"].iloc[0], g["b"].iloc[0]
        print(f"\n{title}, {d}: fitted (a, b) = ({a:.3f}, {b:+.2f} dB), at the true positions "
              f"({a0:.3f}, {b0:+.2f} dB): a y + b at -70 dBm {a * -70 + b:.2f} against "
              f"{a0 * -70 + b0:.2f} dBm")


def _lt(tmp: Path, month: str, sets: list[str], name: str):
    from fpkit.importers.fingerprint_sets import import_fingerprints
    db = SHARED / "uji_longterm" / "db" / month
    import_fingerprints([db / s for s in sets], "uji-longterm", tmp / name)
    return load_training(tmp / name)


def part_ujilt() -> None:
    s3 = [f"tst{i:02d}" for i in range(1, 6)]
    a5 = [f"tst{i:02d}" for i in range(6, 11)]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        tr01, b01 = _lt(tmp, "01", ["trn01"], "trn01")
        tr25, b25 = _lt(tmp, "25", ["trn01"], "trn25")
        t01, _ = _lt(tmp, "01", s3, "s3_01")
        t25, _ = _lt(tmp, "25", s3, "s3_25")
        a25, _ = _lt(tmp, "25", a5, "a5_25")
    within = {}
    for title, (tr, b, te) in (
            ("month 01: train S3 trn01, test S3 tst01-05 (within a month)", (tr01, b01, t01)),
            ("month 25: train S3 trn01, test S3 tst01-05 (within a month)", (tr25, b25, t25)),
            ("month 25: train S3 trn01, test Galaxy A5 tst06-10 (other device)",
             (tr25, b25, a25)),
            ("across time: train month 01 S3 trn01, test month 25 S3 tst01-05",
             (tr01, b01, t25))):
        models: dict = {}
        r = run_methods(tr, b, te, models)
        if "within" in title:
            gather(within, r)
        transforms_vs_true_positions(models["gp"], te, r["_transforms"], title)
        table({k: [v] for k, v in r.items()}, f"UJI long-term {title}")
        print("\nFloors (3 and 5) hidden: " + "; ".join(
            f"{k} {v.mean():.4f}" for k, v in hidden_floors(models["gp"], te).items()))
    table(within, "UJI long-term, within a month: months 01 and 25 pooled")


def part_speed() -> None:
    import threadpoolctl
    from scipy.optimize import minimize
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

    from fpkit.localize.calibration import loglik_grid
    rng = np.random.default_rng(0)
    n_ap, n_grid, n_train = 200, 2000, 400
    ap_xy = rng.uniform(0, 100, (n_ap, 2))
    grid = np.column_stack([g.ravel() for g in np.meshgrid(np.linspace(0, 100, 50),
                                                           np.linspace(0, 40, 40))])[:n_grid]
    train_xy = rng.uniform([0, 0], [100, 40], (n_train, 2))

    def rss(xy):
        d = np.linalg.norm(xy[:, None] - ap_xy[None], axis=2)
        return np.maximum(-40 - 25 * np.log10(d + 1) + rng.normal(0, 4, d.shape), -100)

    y = rss(train_xy)
    test_xy = rng.uniform([0, 0], [100, 40], (2000, 2))
    obs = 1.1 * rss(test_xy) + 5
    heard = obs > -95
    from fpkit import gp as G
    with threadpoolctl.threadpool_limits(1):
        t0 = time.perf_counter()
        ell, ratio, _ = G.fit_per_output(train_xy, y)
        model = G.IndependentGPs(lengthscale=ell, noise_ratio=ratio).fit(train_xy, y)
        mu, s2 = model.predict(grid)
        t_fit = time.perf_counter() - t0
        t0 = time.perf_counter()
        for s in range(0, len(obs), 500):
            L, A, B = loglik_grid(obs[s:s + 500], mu, np.maximum(s2, 25), heard=heard[s:s + 500])
            L.argmax(axis=1)
        t_pred = time.perf_counter() - t0
        # end to end: the default localizer's predict on the same floor (2,000 fingerprints,
        # one device)
        import pandas as pd

        from fpkit.buildings import Building
        from fpkit.localize import FingerprintSet

        def fpset(xy, Y, prefix):
            ids = np.array([f"{prefix}{i}" for i in range(len(xy))])
            r, c = np.nonzero(Y > -95)
            return FingerprintSet(
                pd.DataFrame({"fp_id": ids, "building_id": "S",
                              "floor": pd.array([0] * len(xy), dtype="Int32"),
                              "device_model": "phone", "x_m": xy[:, 0], "y_m": xy[:, 1]}),
                pd.DataFrame({"fp_id": ids[r], "bssid": [f"ap{j:03d}" for j in c],
                              "rss_dbm": Y[r, c]}))
        ring = np.array([[0, 0], [100, 0], [100, 40], [0, 40], [0, 0]], float)
        site = {"S": Building("S", "synthetic", (0,), None, ring)}
        loc = BlendLocalizer(GPLocalizer(map=MapSettings(support_m=None))).fit(
            fpset(train_xy, y, "t"), site)
        test_set = fpset(test_xy, obs, "q")
        e2e = {}
        for mode in ("device", "fingerprint"):
            loc.calibrated(True, mode)
            t0 = time.perf_counter()
            loc.predict(test_set)
            e2e[mode] = time.perf_counter() - t0
        # the straightforward way, on a small sample, same run
        t0 = time.perf_counter()
        k = ConstantKernel(50.0) * Matern(10.0, nu=0.5) + WhiteKernel(5.0)
        n_base_ap = 10
        sk = [GaussianProcessRegressor(k, normalize_y=True).fit(train_xy, y[:, j])
              for j in range(n_base_ap)]
        t_sk_fit = (time.perf_counter() - t0) * n_ap / n_base_ap
        t0 = time.perf_counter()
        mus, sds = zip(*(g.predict(grid, return_std=True) for g in sk))
        t_sk_grid = (time.perf_counter() - t0) * n_ap / n_base_ap
        mu_b = np.column_stack(mus + tuple(mu[:, n_base_ap:].T))
        s2_b = np.column_stack([np.square(s) for s in sds] + list(s2[:, n_base_ap:].T))
        n_base_fp, n_base_pts = 2, 100
        t0 = time.perf_counter()
        for t in range(n_base_fp):
            h = heard[t]
            for v in range(n_base_pts):
                def nll(p, v=v, h=h, t=t):
                    m = p[0] * mu_b[v, h] + p[1]
                    s = p[0] ** 2 * s2_b[v, h]
                    return 0.5 * np.sum((obs[t, h] - m) ** 2 / s + np.log(2 * np.pi * s))
                minimize(nll, [1.0, 0.0], bounds=[(0.8, 1.2), (-20, 20)], method="L-BFGS-B")
        t_base_per_fp = (time.perf_counter() - t0) / n_base_fp * n_grid / n_base_pts
    print("\n### Speed: one floor, 200 APs, 2,000 reference points, 400 training fingerprints, "
          "one core\n")
    print("| step | fpkit | straightforward | ratio |")
    print("|---|---|---|---|")
    print(f"| fit 200 per-AP GPs + radio map | {t_fit:.2f} s | {t_sk_fit + t_sk_grid:.1f} s "
          f"(sklearn, extrapolated from {n_base_ap} APs) | {(t_sk_fit + t_sk_grid) / t_fit:.0f}x |")
    print(f"| locate with calibration, per fingerprint | {t_pred / len(obs) * 1e3:.3f} ms "
          f"({len(obs) / t_pred:,.0f} fingerprints/s) | {t_base_per_fp * 1e3:,.0f} ms "
          f"(scipy per point, extrapolated from {n_base_pts} points) | "
          f"{t_base_per_fp / (t_pred / len(obs)):,.0f}x |")
    n_grid_used = len(loc.gp_.floors_[("S", 0)].grid_xy)
    for mode, t in e2e.items():
        print(f"| BlendLocalizer.predict, calibration per {mode} ({n_grid_used:,} reference "
              f"points, "
              f"everything included) | {len(obs) / t:,.0f} fingerprints/s | | |")
    from fpkit.importers.fingerprint_sets import import_fingerprints
    with tempfile.TemporaryDirectory() as tmp:
        import_fingerprints([SHARED / "ujiindoorloc" / "trainingData.csv.gz"], "ujiindoorloc",
                            Path(tmp) / "uji")
        train, buildings = load_training(Path(tmp) / "uji")
    for jobs in (1, 2):
        t0 = time.perf_counter()
        m = BlendLocalizer(GPLocalizer(n_jobs=jobs)).fit(train, buildings).gp_
        print(f"\nUJIIndoorLoc: all {len(m.floors_)} floors ({len(train):,} fingerprints, "
              f"{sum(len(f.bssids) for f in m.floors_.values())} per-floor APs, "
              f"{sum(len(f.grid_xy) for f in m.floors_.values()):,} reference points) fitted in "
              f"{time.perf_counter() - t0:.1f} s with n_jobs={jobs}")


def part_sparse() -> None:
    """UJIIndoorLoc leave one phone out with a sparse survey: 15% of the other phones'
    fingerprints kept (seeded), building and floor given."""
    from fpkit.importers.fingerprint_sets import import_fingerprints
    with tempfile.TemporaryDirectory() as tmp:
        import_fingerprints([SHARED / "ujiindoorloc" / "trainingData.csv.gz"], "ujiindoorloc",
                            Path(tmp) / "uji")
        train, buildings = load_training(Path(tmp) / "uji")
    rng = np.random.default_rng(0)
    keep = rng.uniform(size=len(train)) < 0.15
    res: dict = {}
    for ph in sorted(train.meta["device_model"].unique()):
        te = (train.meta["device_model"] == ph).to_numpy()
        gather(res, run_methods(train.subset(~te & keep), buildings, train.subset(te)))
    table(res, f"UJIIndoorLoc, sparse survey: leave one phone out (16 folds), 15% of the "
               f"training fingerprints kept ({int((keep).sum()):,} of {len(train):,} before "
               f"the held-out phone's), building and floor given, Web-Mercator m")


def part_recovery() -> None:
    """Transform recovery on the simulator (:func:`fpkit.sim.fingerprints.calibration_survey`):
    a floor surveyed by identity phones, five test phones per seed with a in [0.85, 1.15],
    b in [-12, 12] dB, thresholds in [-92, -86] dBm, 30 fingerprints each."""
    from fpkit.sim.fingerprints import TestPhone, calibration_survey
    rows = []
    for seed in range(10):
        rng = np.random.default_rng(100 + seed)
        phones = [TestPhone(f"p{i}", float(rng.uniform(0.85, 1.15)), float(rng.uniform(-12, 12)),
                            float(rng.uniform(-92, -86))) for i in range(5)]
        train, b, test = calibration_survey(seed, phones, n_test=30)
        gp = BlendLocalizer().fit(train, b)
        p = gp.predict(test)
        unc = gp.calibrated(False).predict(test)["error_m"].mean()
        dev = test.meta["device_model"].to_numpy()
        for ph in phones:
            g = p[(dev == ph.device_model) & p["a"].notna().to_numpy()]
            a, bb = g["a"].iloc[0], g["b"].iloc[0]
            rows.append((seed, ph.device_model, ph.gain, ph.offset_db, a, bb, a - ph.gain,
                         (a - ph.gain) * -70 + bb - ph.offset_db, g["error_m"].mean(),
                         p["error_m"].mean(), unc))
    r = np.array([x[2:] for x in rows], float)
    da, d70 = np.abs(r[:, 4]), np.abs(r[:, 5])
    print(f"\n### Transform recovery on the simulator ({len(rows)} phones, 10 seeds)\n")
    print(f"|da|: mean {da.mean():.3f}, p90 {np.quantile(da, 0.9):.3f}, max {da.max():.3f}; "
          f"within 0.05: {np.mean(da <= 0.05):.2f}")
    print(f"|d(a y + b)| at -70 dBm: mean {d70.mean():.2f}, p90 {np.quantile(d70, 0.9):.2f}, "
          f"max {d70.max():.2f} dB; within 1.5 dB: {np.mean(d70 <= 1.5):.2f}")
    print(f"both within tolerance: {np.mean((da <= 0.05) & (d70 <= 1.5)):.2f}")
    per_seed = {x[0]: (x[9], x[10]) for x in rows}
    e = np.array(list(per_seed.values()))
    print(f"mean error calibrated {e[:, 0].mean():.2f} m, uncalibrated {e[:, 1].mean():.2f} m "
          f"(calibrated better on {int((e[:, 0] < e[:, 1]).sum())} of {len(e)} seeds)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", default="recovery,demo,mdcc,uji,sparse,ujilt,speed")
    args = ap.parse_args()
    for part in args.parts.split(","):
        t0 = time.perf_counter()
        parts = {"recovery": part_recovery, "demo": part_demo, "mdcc": part_mdcc,
                 "uji": part_uji, "sparse": part_sparse, "ujilt": part_ujilt,
                 "speed": part_speed}
        parts[part]()
        print(f"\n({part}: {time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    from _results import run
    run("localize", main)

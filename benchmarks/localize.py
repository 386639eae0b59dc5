"""Localization on real data and its speed.

Parts (``--parts``, default all):

``mdcc``
    The real campaign (``../shared/data/mdcc``, ingested and processed with
    ``datasets/mdcc-campaign.toml``): per floor with 20+ valid point fingerprints from 2+
    devices, leave one device out: test on its valid point fingerprints, train on everything
    valid (point and path) from the other devices of that floor. Also the issue's reference:
    WKNN (k = 3, -100 dBm) on point fingerprints only.
``uji``
    UJIIndoorLoc training set: leave one phone out (train on the other 15 phones), per
    building/floor as given, plus the floor classifier's hit rate with building and floor hidden.
    Errors in the data set's Web-Mercator metres (about 1.3x ground metres).
``ujilt``
    UJI long-term, month 25: train on the Galaxy S3's trn01, test on the Galaxy A5's
    tst06-tst10 and on the S3's own tst01-tst05.
``speed``
    One synthetic floor (200 APs, 2,000 reference points): prediction throughput with
    calibration on one core against a straightforward implementation (scikit-learn
    ``GaussianProcessRegressor`` per AP, ``scipy.optimize.minimize`` per reference point for
    (a, b)) in the same run; and the fit time of all UJIIndoorLoc floors.

Usage: ``python benchmarks/localize.py [--parts mdcc,uji,ujilt,speed]``.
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

from fpkit.localize import GPLocalizer, WKNNLocalizer, load_training  # noqa: E402
from fpkit.localize.evaluate import summarize  # noqa: E402

SHARED = Path(os.environ.get("FPKIT_SHARED_DATA", ROOT.parent / "shared" / "data"))
METHODS = ("GP calibrated", "GP uncalibrated", "WKNN (tuned)", "WKNN k=3 (untuned)")


def run_methods(train, buildings, test) -> dict[str, tuple[np.ndarray, float]]:
    out = {}
    t0 = time.perf_counter()
    gp = GPLocalizer().fit(train, buildings)
    t1 = time.perf_counter()
    out["GP calibrated"] = (gp.predict(test)["error_m"].to_numpy(), time.perf_counter() - t0)
    t2 = time.perf_counter()
    gp.calibrate = False
    out["GP uncalibrated"] = (gp.predict(test)["error_m"].to_numpy(),
                              (t1 - t0) + time.perf_counter() - t2)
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
    return out


def table(results: dict[str, list], title: str, extra: dict | None = None) -> None:
    print(f"\n### {title}\n")
    print("| method | n | mean m | median m | 80th pct m | time s |")
    print("|---|---|---|---|---|---|")
    for name, parts in {**results, **(extra or {})}.items():
        e = np.concatenate([p[0] for p in parts])
        s = summarize(e)
        print(f"| {name} | {s['n']} | {s['mean_m']:.2f} | {s['median_m']:.2f} | "
              f"{s['p80_m']:.2f} | {sum(p[1] for p in parts):.1f} |")


def part_mdcc() -> None:
    from fpkit.io import ingest
    from fpkit.process import process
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
            for k, v in r.items():
                res[k].append(v)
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
    print("\n| floor | held-out device | test fps | GP cal. mean | GP uncal. mean | WKNN mean | "
          "WKNN k=3 mean |")
    print("|---|---|---|---|---|---|---|")
    for row in per_floor:
        print(f"| {row[0]} | {row[1]} | {row[2]} | {row[3]:.1f} | {row[4]:.1f} | {row[5]:.1f} | "
              f"{row[6]:.1f} |")


def part_uji() -> None:
    from fpkit.io.fingerprint_sets import import_fingerprints
    with tempfile.TemporaryDirectory() as tmp:
        import_fingerprints([SHARED / "ujiindoorloc" / "trainingData.csv.gz"], "ujiindoorloc",
                            Path(tmp) / "uji")
        train, buildings = load_training(Path(tmp) / "uji")
    res = {m: [] for m in METHODS}
    hits, total = 0, 0
    for ph in sorted(train.meta["device_model"].unique()):
        te = (train.meta["device_model"] == ph).to_numpy()
        test = train.subset(te)
        r = run_methods(train.subset(~te), buildings, test)
        for k, v in r.items():
            res[k].append(v)
        gp = WKNNLocalizer(k=3).fit(train.subset(~te), buildings)
        pred = gp.floor_classifier_.predict(test)
        truth = list(zip(test.meta["building_id"], test.meta["floor"].astype(int)))
        hits += sum(p == t for p, t in zip(pred, truth))
        total += len(truth)
        print(f"  {ph}: {te.sum()} fps, " + ", ".join(
            f"{k} {np.nanmean(v[0]):.2f}" for k, v in r.items()), flush=True)
    table(res, "UJIIndoorLoc training set: leave one phone out (16 folds), Web-Mercator m")
    print(f"\nbuilding+floor hit rate of the floor classifier (k-NN, k=3), building and floor "
          f"hidden: {hits / total:.4f} ({hits} of {total})")


def part_ujilt() -> None:
    from fpkit.io.fingerprint_sets import import_fingerprints
    db = SHARED / "uji_longterm" / "db" / "25"
    with tempfile.TemporaryDirectory() as tmp:
        import_fingerprints([db / "trn01"], "uji-longterm", Path(tmp) / "trn")
        import_fingerprints([db / f"tst{i:02d}" for i in range(6, 11)], "uji-longterm",
                            Path(tmp) / "a5")
        import_fingerprints([db / f"tst{i:02d}" for i in range(1, 6)], "uji-longterm",
                            Path(tmp) / "s3")
        train, buildings = load_training(Path(tmp) / "trn")
        a5, _ = load_training(Path(tmp) / "a5")
        s3, _ = load_training(Path(tmp) / "s3")
    for name, test in (("Galaxy A5 (2017) tst06-10 (other device)", a5),
                       ("Galaxy S3 tst01-05 (same device)", s3)):
        r = run_methods(train, buildings, test)
        table({k: [v] for k, v in r.items()}, f"UJI long-term month 25: train S3 trn01, test "
                                              f"{name}")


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
        model = G.IndependentGPs(train_xy, y, lengthscale=ell, noise_ratio=ratio)
        mu, s2 = model.predict(grid)
        t_fit = time.perf_counter() - t0
        t0 = time.perf_counter()
        for s in range(0, len(obs), 500):
            L, A, B = loglik_grid(obs[s:s + 500], mu, np.maximum(s2, 25), heard=heard[s:s + 500])
            L.argmax(axis=1)
        t_pred = time.perf_counter() - t0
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
    from fpkit.io.fingerprint_sets import import_fingerprints
    with tempfile.TemporaryDirectory() as tmp:
        import_fingerprints([SHARED / "ujiindoorloc" / "trainingData.csv.gz"], "ujiindoorloc",
                            Path(tmp) / "uji")
        train, buildings = load_training(Path(tmp) / "uji")
    for jobs in (1, 2):
        t0 = time.perf_counter()
        m = GPLocalizer(n_jobs=jobs).fit(train, buildings)
        print(f"\nUJIIndoorLoc: all {len(m.floors_)} floors ({len(train):,} fingerprints, "
              f"{sum(len(f.bssids) for f in m.floors_.values())} per-floor APs, "
              f"{sum(len(f.grid_xy) for f in m.floors_.values()):,} reference points) fitted in "
              f"{time.perf_counter() - t0:.1f} s with n_jobs={jobs}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", default="mdcc,uji,ujilt,speed")
    args = ap.parse_args()
    for part in args.parts.split(","):
        t0 = time.perf_counter()
        {"mdcc": part_mdcc, "uji": part_uji, "ujilt": part_ujilt, "speed": part_speed}[part]()
        print(f"\n({part}: {time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()

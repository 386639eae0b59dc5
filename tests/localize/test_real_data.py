"""The public data set importers and the localizers on real data."""

from __future__ import annotations

import gzip

import numpy as np
import pandas as pd
import pytest

from fpkit.importers.fingerprint_sets import (
    FingerprintFormatError,
    import_fingerprints,
    read_uji_longterm,
    read_ujiindoorloc,
)
from fpkit.localize import (
    BlendLocalizer,
    FingerprintSet,
    FloorSettings,
    GPLocalizer,
    WKNNLocalizer,
    load_training,
)
from tests.conftest import real_data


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
    gp_model = BlendLocalizer().fit(train, buildings)
    p = gp_model.predict(test)
    assert p["x_m"].notna().all()
    knn = WKNNLocalizer(k=3, weights="distance", representation="raw", unheard_dbm=-105.0)
    e_knn = knn.fit(train, buildings).predict(test)["error_m"].mean()
    assert p["error_m"].mean() < 0.85 * e_knn, (p["error_m"].mean(), e_knn)
    # the GP alone: calibrated beats uncalibrated; the WKNN companion helps the calibrated GP
    # (measured: 2.48 m default, 2.50 the GP alone, 2.56 uncalibrated, k-NN 3.37)
    gp_model.weight = 0.0
    e_alone = gp_model.predict(test)["error_m"].mean()
    gp_model.calibrated(False)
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
    model = GPLocalizer(n_jobs=2, floor=FloorSettings(neighbours=0)).fit(data.subset(~held),
                                                                         buildings)
    hit = {}
    for level, att in (("device", (0.0,)), (-100.0, (0.0,)), ("device", (0.0, 3.0, 6.0))):
        model.floor = model.floor.replace(sensitivity=level, attenuation_db=att)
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
        model.floor = model.floor.replace(neighbours=k)
        p = model.predict(hidden)
        assert p["x_m"].notna().all()
        hit[k] = np.mean([(b, f) == t for b, f, t in zip(p["building_id"], p["floor"], truth)])
    assert hit[10] >= 0.82 and hit[10] >= hit[0] + 0.02, hit

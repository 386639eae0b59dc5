"""Your own fingerprint matrix: ``fpkit import-fingerprints --format wide``, and the README's
recipe that turns an imported dataset into a test file for ``fpkit localize``."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fpkit.cli import main


def _matrix(n: int, seed: int, xy: np.ndarray | None = None) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    ap = np.random.default_rng(99).uniform(0, 40, (8, 2))
    xy = rng.uniform(0, 40, (n, 2)) if xy is None else xy
    d = np.linalg.norm(xy[:, None] - ap[None], axis=2)
    v = np.round(-30 - 25 * np.log10(d + 1) + rng.normal(0, 1.5, d.shape))
    v[v < -80] = 100                                       # not heard
    df = pd.DataFrame(v, columns=[f"AP{j}" for j in range(8)])
    df.insert(0, "east", xy[:, 0])
    df.insert(1, "north", xy[:, 1])
    df.insert(2, "level", 2)
    df.insert(3, "phone", "P1")
    return df


WIDE = ["--format", "wide", "--x-col", "east", "--y-col", "north", "--floor-col", "level",
        "--device-col", "phone"]


def test_a_wide_matrix_imports_and_localizes_by_the_readme_recipe(tmp_path, capsys):
    import fpkit
    gx, gy = np.meshgrid(np.arange(1, 40, 3.0), np.arange(1, 40, 3.0))
    train = _matrix(gx.size, 0, np.column_stack([gx.ravel(), gy.ravel()]))
    train.to_csv(tmp_path / "train.csv", index=False)
    _matrix(30, 1).to_csv(tmp_path / "test.csv", index=False)
    assert main(["import-fingerprints", str(tmp_path / "train.csv"), "--out",
                 str(tmp_path / "train-ds"), *WIDE]) == 0
    assert main(["import-fingerprints", str(tmp_path / "test.csv"), "--out",
                 str(tmp_path / "test-ds"), *WIDE]) == 0
    fp = fpkit.read_table(tmp_path / "train-ds", "fingerprints")
    assert len(fp) == gx.size and (fp["floor"] == 2).all() and (fp["device_model"] == "P1").all()
    rss = fpkit.read_table(tmp_path / "train-ds", "fingerprint_rss")
    assert (rss["rss_dbm"] <= -30).all() and set(rss["bssid"]) <= {f"ap{j}" for j in range(8)}
    assert len(rss) == int((train.filter(like="AP") != 100).to_numpy().sum())
    # the README's recipe: an imported dataset as a test file
    fp = fpkit.read_table(tmp_path / "test-ds", "fingerprints")
    rss = fpkit.read_table(tmp_path / "test-ds", "fingerprint_rss")
    test = rss[["fp_id", "bssid", "rss_dbm"]].merge(
        fp[["fp_id", "building_id", "floor", "device_model", "x_m", "y_m"]], on="fp_id")
    test.to_parquet(tmp_path / "test.parquet", index=False)
    assert main(["localize", str(tmp_path / "test.parquet"), "--train",
                 str(tmp_path / "train-ds"), "--out", str(tmp_path / "pred.parquet")]) == 0
    pred = pd.read_parquet(tmp_path / "pred.parquet")
    assert pred["x_m"].notna().all() and pred["error_m"].mean() < 8.0   # a guess: ~20 m


@pytest.mark.parametrize("edit,message", [
    (lambda d: d.drop(columns=["north"]), r"no column 'north'"),
    (lambda d: d.assign(AP3=d["AP3"].where(d.index != 4, 7.0)),
     r"data row 5, column 'AP3': 7 is not an RSS in \[-120, 0\] dBm"),
    (lambda d: d.assign(level=d["level"].astype(float).where(d.index != 2, 1.5)),
     r"data row 3: floor '1.5' is not a whole number"),
    (lambda d: d.assign(east=d["east"].astype(object).where(d.index != 0, "abc")),
     r"data row 1: east = 'abc' is not a number"),
])
def test_a_bad_wide_file_is_refused_naming_row_and_column(edit, message, tmp_path, capsys):
    edit(_matrix(10, 2)).to_csv(tmp_path / "m.csv", index=False)
    assert main(["import-fingerprints", str(tmp_path / "m.csv"), "--out",
                 str(tmp_path / "ds"), *WIDE]) == 2
    import re
    assert re.search(message, capsys.readouterr().err)
    assert not (tmp_path / "ds").exists()

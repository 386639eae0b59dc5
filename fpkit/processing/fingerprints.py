"""Fingerprints: the located Wi-Fi scans of a campaign's uploads, and their RSS matrix."""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd

from fpkit.processing.labels import amplitudes_by_submission, place_along_path, steps_by_submission

log = logging.getLogger(__name__)




def build_fingerprints(subs: pd.DataFrame, xy: pd.DataFrame, wifi: pd.DataFrame,
                       reading_labels: pd.DataFrame, validity: pd.DataFrame,
                       steps: pd.DataFrame, headings: dict | None = None, *,
                       weights: bool = True) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Fingerprints and their RSS (docs/science.md sec. 4).

    Point uploads: every reading between the start and the end of the collection, averaged per
    access point (mean dBm over the scans that heard it) into one fingerprint at the point label.
    Path uploads: one fingerprint per scan, from its non-stale readings, placed along the path at
    their mean arrival time (:func:`fpkit.processing.labels.place_along_path`; ``headings`` and
    ``weights`` as :func:`fpkit.processing.labels.label_readings`). Uploads without a label (or
    whose building has no frame) give no fingerprint.

    Returns
    -------
    (fingerprints, fingerprint_rss) : DataFrames
        The tables of those names (without lat/lon).
    """
    meta = subs[["submission_id", "participant_id", "building_id", "floor", "mode",
                 "device_model", "start_ms", "end_ms"]].merge(xy, on="submission_id") \
        .merge(validity[["submission_id", "valid"]], on="submission_id")
    meta = meta.set_index("submission_id")

    # point uploads
    pt = wifi.merge(meta[meta["mode"] == "point"][["start_ms", "end_ms", "start_x_m"]],
                    left_on="submission_id", right_index=True)
    pt = pt[(pt["t_ms"] >= pt["start_ms"]) & (pt["t_ms"] <= pt["end_ms"])
            & pt["start_x_m"].notna()]
    pt = pt.assign(fp_id=pt["submission_id"] + "-p")
    pt_rss = pt.groupby(["fp_id", "bssid"], sort=False).agg(
        rss_dbm=("rss_dbm", "mean"), n_heard=("scan_num", "nunique")).reset_index()
    pt_fp = pt.groupby("fp_id", sort=False).agg(
        submission_id=("submission_id", "first"), t_ms=("t_ms", "mean"),
        n_scans=("scan_num", "nunique")).reset_index()
    sm = meta.loc[pt_fp["submission_id"]]
    pt_fp["x_m"], pt_fp["y_m"] = sm["start_x_m"].to_numpy(), sm["start_y_m"].to_numpy()
    pt_fp["label_method"] = "point"

    # path uploads
    rl = reading_labels[~reading_labels["stale"].astype(bool)]
    rl = rl.assign(fp_id=rl["submission_id"] + "-" + rl["scan_num"].astype(str))
    pa_fp = rl.groupby("fp_id", sort=False).agg(
        submission_id=("submission_id", "first"), t_ms=("t_ms", "mean"),
        label_method=("label_method", "first")).reset_index()
    pa_fp["n_scans"] = 1
    x = np.full(len(pa_fp), np.nan)
    y = np.full(len(pa_fp), np.nan)
    st = steps_by_submission(steps)
    amp = amplitudes_by_submission(steps) if weights else {}
    for sid, idx in pa_fp.groupby("submission_id").indices.items():
        m = meta.loc[sid]
        p = m.path_xy
        if p is None:
            continue
        pos, _ = place_along_path(p, st.get(sid), m.start_ms, m.end_ms,
                                  pa_fp["t_ms"].to_numpy(float)[idx], amp.get(sid),
                                  (headings or {}).get(sid))
        x[idx], y[idx] = pos[:, 0], pos[:, 1]
    pa_fp["x_m"], pa_fp["y_m"] = x, y
    rl_w = wifi.merge(rl[["submission_id", "scan_num", "bssid", "t_ms", "fp_id"]],
                      on=["submission_id", "scan_num", "bssid", "t_ms"])
    pa_rss = rl_w.groupby(["fp_id", "bssid"], sort=False).agg(
        rss_dbm=("rss_dbm", "mean"), n_heard=("scan_num", "size")).reset_index()

    fp = pd.concat([pt_fp, pa_fp], ignore_index=True)
    rss = pd.concat([pt_rss, pa_rss], ignore_index=True)
    n_aps = rss.groupby("fp_id").size()
    fp["n_aps"] = fp["fp_id"].map(n_aps).fillna(0).astype(np.int32)
    sm = meta.loc[fp["submission_id"]]
    for k in ("participant_id", "building_id", "floor", "mode", "device_model", "valid"):
        fp[k] = sm[k].to_numpy()
    return fp, with_floors(rss, fp)


def with_floors(rss: pd.DataFrame, fingerprints: pd.DataFrame) -> pd.DataFrame:
    """``rss`` (``fingerprint_rss`` rows) with each reading's ``building_id`` and ``floor``
    from its fingerprint's row of ``fingerprints``: the keys the table's files are grouped
    by, so that one floor's readings are read without the rest (fpkit.io.dataset.read_partition).

    Raises
    ------
    ValueError
        A reading whose fingerprint is not in ``fingerprints``.
    """
    at = pd.Index(fingerprints["fp_id"]).get_indexer(rss["fp_id"])
    if (at < 0).any():
        raise ValueError(f"reading of fingerprint {rss['fp_id'].iloc[int(np.argmax(at < 0))]!r}"
                         f", which is not among the fingerprints")
    out = rss.drop(columns=[c for c in ("building_id", "floor") if c in rss.columns])
    out.insert(1, "building_id", fingerprints["building_id"].to_numpy(object)[at])
    out.insert(2, "floor", pd.array(fingerprints["floor"].to_numpy()[at], dtype="Int32"))
    return out


def _positions(values: pd.Series, labels: list) -> np.ndarray:
    """Each value's position in ``labels`` (-1 if absent): the distinct values looked up once
    (a string index's lookup of every row is several times slower)."""
    codes, uniques = pd.factorize(values)
    where = pd.Index(labels).get_indexer(uniques)
    return np.where(codes >= 0, where[np.maximum(codes, 0)], -1) if len(where) else \
        np.full(len(codes), -1)


def fingerprint_matrix(fingerprints: pd.DataFrame, rss: pd.DataFrame, *,
                       fill_dbm: float = -100.0, bssids: list[str] | None = None
                       ) -> tuple[np.ndarray, list[str], list[str]]:
    """The wide RSS matrix of fingerprints x access points.

    Parameters
    ----------
    fingerprints, rss : DataFrame
        ``fingerprints`` (``fp_id``) and ``fingerprint_rss`` (``fp_id, bssid, rss_dbm``) rows.
    fill_dbm : float
        Value for an access point a fingerprint did not hear, dBm (default -100 dBm, below the
        weakest reading phones report; use NaN to keep "unheard" distinct).
    bssids : list of str, optional
        Column order (e.g. a training set's); access points not in it are dropped.

    Returns
    -------
    (matrix, fp_ids, bssids)
        ``matrix[i, j]`` is fingerprint ``fp_ids[i]``'s RSS of ``bssids[j]``, dBm, float64.
    """
    fp_ids = fingerprints["fp_id"].tolist()
    if bssids is None:
        bssids = sorted(rss.loc[rss["fp_id"].isin(fp_ids), "bssid"].unique().tolist())
    row = _positions(rss["fp_id"], fp_ids)
    col = _positions(rss["bssid"], bssids)
    ok = (row >= 0) & (col >= 0)
    m = np.full((len(fp_ids), len(bssids)), fill_dbm, dtype=float)
    m[row[ok], col[ok]] = rss["rss_dbm"].to_numpy(float)[ok]
    return m, fp_ids, list(bssids)

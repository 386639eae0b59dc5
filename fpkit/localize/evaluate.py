"""Localization error summaries: Table 6.7 (mean and 80th percentile per building/floor and
device) and error CDF figures."""

from __future__ import annotations

import numpy as np
import pandas as pd


def summarize(errors) -> dict:
    """Mean, median and 80th percentile (m) and count of the finite errors."""
    e = np.asarray(errors, float)
    e = e[np.isfinite(e)]
    if not len(e):
        return {"n": 0, "mean_m": np.nan, "median_m": np.nan, "p80_m": np.nan}
    return {"n": len(e), "mean_m": float(e.mean()), "median_m": float(np.median(e)),
            "p80_m": float(np.quantile(e, 0.8))}


def error_table(pred: pd.DataFrame, device: pd.Series | np.ndarray | None = None
                ) -> pd.DataFrame:
    """Table 6.7: mean and 80th-percentile error per building/floor and device, with "all"
    rows and columns.

    Parameters
    ----------
    pred : DataFrame
        A localizer's output with ``error_m``.
    device : array, optional
        The test fingerprints' device models, in ``pred`` order.

    Returns
    -------
    DataFrame
        Index: ``"<building>/<floor>"`` and ``"all"``; columns ``(device, "mean_m" | "p80_m" |
        "n")`` with a device ``"all"``, and ``(device, "cov95")`` (the share of truths within
        ``radius95_m``) when the predictions carry error radii.
    """
    if "error_m" not in pred:
        raise ValueError("the predictions have no error_m (the test data had no truth)")
    d = pd.DataFrame({"bf": pred["building_id"].astype(str) + "/" + pred["floor"].astype(str),
                      "device": np.asarray(device if device is not None else
                                           ["all"] * len(pred), dtype=object),
                      "e": pred["error_m"].to_numpy(float),
                      "r95": pred["radius95_m"].to_numpy(float) if "radius95_m" in pred
                      else np.nan})
    d = d[np.isfinite(d["e"])]
    radii = bool(np.isfinite(d["r95"]).any())
    rows = {}
    for bf in sorted(d["bf"].unique()) + ["all"]:
        part = d if bf == "all" else d[d["bf"] == bf]
        row = {}
        for dev in sorted(d["device"].unique()) + (["all"] if d["device"].nunique() > 1 else []):
            sel = part if dev == "all" else part[part["device"] == dev]
            s = summarize(sel["e"])
            row[(dev, "mean_m")], row[(dev, "p80_m")], row[(dev, "n")] = \
                s["mean_m"], s["p80_m"], s["n"]
            if radii:
                ok = np.isfinite(sel["r95"])
                row[(dev, "cov95")] = float((sel["e"][ok] <= sel["r95"][ok]).mean()) \
                    if ok.any() else np.nan
        rows[bf] = row
    out = pd.DataFrame.from_dict(rows, orient="index")
    out.columns = pd.MultiIndex.from_tuples(out.columns)
    return out


def format_error_table(table: pd.DataFrame) -> str:
    """Plain-text rendering of :func:`error_table` (mean / 80th percentile in metres)."""
    devices = list(dict.fromkeys(c[0] for c in table.columns))
    cov = any(c[1] == "cov95" for c in table.columns)
    w = 29 if cov else 22
    head = f"{'building/floor':<16}" + "".join(f"{d[:w - 4]:>{w}}" for d in devices)
    # each label right-aligned over its column, as the numbers are
    sub = f"{'':<16}" + "".join(f"{'mean':>8}{'p80':>7}{'n':>7}" + (f"{'cov95':>7}" if cov else "")
                                 for _ in devices)
    lines = [head, sub]
    for idx, r in table.iterrows():
        cells = []
        for d in devices:
            n = r[(d, "n")]
            c95 = r.get((d, "cov95"), np.nan)
            cells.append(f"{'-':>{w}}" if not n or pd.isna(n) else
                         f"{r[(d, 'mean_m')]:>8.2f}{r[(d, 'p80_m')]:>7.2f}{int(n):>7d}"
                         + (f"{c95:>7.2f}" if cov else ""))
        lines.append(f"{idx:<16}" + "".join(cells))
    return "\n".join(lines)

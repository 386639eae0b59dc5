"""The building/floor classifier and the shared prediction bookkeeping (reference grids:
:func:`fpkit.buildings.reference_grid`)."""

from __future__ import annotations

import numpy as np
import pandas as pd
from sklearn.base import BaseEstimator

from fpkit.localize.data import FingerprintSet, LocalizeError

FloorKey = tuple[str, int]


NO_READINGS = "no readings: the fingerprint heard no access point"


def reading_counts(test: FingerprintSet) -> np.ndarray:
    """Readings per fingerprint of ``test``, in ``meta`` order (n,)."""
    per = test.rss.groupby("fp_id").size()
    return per.reindex(test.meta["fp_id"].to_numpy()).fillna(0).to_numpy(np.int64)


def floor_keys(meta: pd.DataFrame) -> list[FloorKey | None]:
    out = []
    for b, f in zip(meta["building_id"], meta["floor"]):
        out.append(None if b is None or pd.isna(b) or pd.isna(f) else (str(b), int(f)))
    return out


class FloorClassifier(BaseEstimator):
    """Building and floor of a fingerprint: k nearest training fingerprints in RSS space
    (Euclidean over the union of training APs, unheard at ``fill_dbm``), majority vote.

    Fitted: ``bssids_`` (the APs, columns of ``X_``), ``labels_`` (the floors), ``X_``
    (training fingerprints x APs, dBm), ``y_`` (each training fingerprint's index into
    ``labels_``); the neighbour search is rebuilt from them (:meth:`fit_arrays`), so a saved
    model holds only these arrays."""

    def __init__(self, k: int = 3, fill_dbm: float = -100.0):
        self.k, self.fill_dbm = k, fill_dbm

    def fit(self, train: FingerprintSet) -> "FloorClassifier":
        keys = floor_keys(train.meta)
        ok = np.array([k is not None for k in keys])
        if not ok.any():
            raise LocalizeError("no training fingerprint has a building and floor")
        t = train.subset(ok)
        bssids = sorted(t.rss["bssid"].unique())
        labels = sorted({k for k in keys if k is not None})
        index = {k: i for i, k in enumerate(labels)}
        y = np.array([index[k] for k in keys if k is not None])
        return self.fit_arrays(self._offsets(t, bssids), y, labels, bssids)

    def _offsets(self, fs: FingerprintSet, bssids: list[str]):
        """``rss - fill_dbm`` of ``fs`` over ``bssids`` as a CSR matrix (zero: unheard or
        an AP outside ``bssids``)."""
        from scipy import sparse
        row = pd.Index(fs.meta["fp_id"]).get_indexer(fs.rss["fp_id"])
        col = pd.Index(bssids).get_indexer(fs.rss["bssid"])
        ok = (row >= 0) & (col >= 0)
        flat = row[ok].astype(np.int64) * max(len(bssids), 1) + col[ok]
        v = fs.rss["rss_dbm"].to_numpy(float)[ok] - self.fill_dbm
        # a reading given twice: the last one, as the dense matrix keeps it
        last = len(flat) - 1 - np.unique(flat[::-1], return_index=True)[1]
        flat, v = flat[last], v[last]
        return sparse.csr_matrix((v, (flat // max(len(bssids), 1), flat % max(len(bssids), 1))),
                                 shape=(len(fs), len(bssids)))

    def fit_arrays(self, X, y: np.ndarray, labels: list[FloorKey],
                   bssids: list[str]) -> "FloorClassifier":
        """Fit on a training matrix ``X`` (fingerprints x ``bssids``: sparse ``rss -
        fill_dbm`` as :meth:`fit` builds it, or dense dBm with unheard at ``fill_dbm``, as
        models saved before it held) and label indices ``y`` into ``labels``."""
        from scipy import sparse
        from sklearn.neighbors import KNeighborsClassifier
        if not sparse.issparse(X):
            X = sparse.csr_matrix(np.asarray(X, float) - self.fill_dbm)
        self.X_, self.y_ = X.tocsr(), np.asarray(y)
        self.labels_ = [tuple(k) for k in labels]
        self.bssids_ = list(bssids)
        self.clf_ = KNeighborsClassifier(n_neighbors=min(self.k, len(self.y_)))
        self.clf_.fit(self.X_, self.y_)
        return self

    def predict(self, test: FingerprintSet) -> list[FloorKey]:
        m = self._offsets(test, self.bssids_)
        return [self.labels_[i] for i in self.clf_.predict(m)]

    def rank(self, test: FingerprintSet, n_neighbours: int = 50) -> list[list[FloorKey]]:
        """Every floor, most likely first, per test fingerprint: the k-NN vote's floor (as
        :meth:`predict`), then the floors of the next nearest training fingerprints in order
        of distance, then the rest (in label order)."""
        m = self._offsets(test, self.bssids_)
        first = self.clf_.predict(m)
        n = min(n_neighbours, len(self.y_))
        near = self.y_[self.clf_.kneighbors(m, n_neighbors=n, return_distance=False)]
        out = []
        for f, row in zip(first, near):
            order = list(dict.fromkeys([int(f), *map(int, row), *range(len(self.labels_))]))
            out.append([self.labels_[i] for i in order])
        return out


def resolve_floors(test: FingerprintSet, known: set, classifier: FloorClassifier | None,
                   aps: dict[FloorKey, set[str]] | None = None
                   ) -> tuple[list[FloorKey | None], list[str], list[str | None]]:
    """Which floor model locates each test fingerprint.

    A fingerprint without building and floor gets the classifier's floor; when ``aps`` (the
    APs of each floor's model) is given and that floor's model shares no AP with the
    fingerprint, the next floor in the classifier's ranking that shares one
    (:meth:`FloorClassifier.rank`), so that a fingerprint is located somewhere rather than
    nowhere. A fingerprint without building and floor that has no readings at all gets no
    floor (there is nothing to choose one by). Returns per fingerprint: the floor key (None
    when it cannot be located), where it came from (``"given"`` or ``"predicted"``), and the
    reason when it is None.
    """
    given = floor_keys(test.meta)
    empty = reading_counts(test) == 0
    need = [i for i, k in enumerate(given) if k is None and not empty[i]]
    predicted = {}
    if need and classifier is not None:
        sub = test.subset(np.isin(np.arange(len(test)), need))
        if aps is None:
            predicted = dict(zip(need, classifier.predict(sub)))
        else:
            heard = sub.rss.groupby("fp_id")["bssid"].agg(set)
            for i, fid, ranked in zip(need, sub.meta["fp_id"], classifier.rank(sub)):
                mine = heard.get(fid, set())
                shares = [k for k in ranked if k in known and mine & aps.get(k, set())]
                predicted[i] = shares[0] if shares else ranked[0]
    keys, source, reason = [], [], []
    for i, k in enumerate(given):
        if k is None:
            k = predicted.get(i)
            source.append("predicted")
        else:
            source.append("given")
        if k is None:
            keys.append(None)
            reason.append(NO_READINGS if empty[i] else
                          "no building/floor given and no classifier")
        elif k not in known:
            keys.append(None)
            b = test.meta.at[i, "building_id"]
            trained = sorted({kb for kb, _ in known})
            reason.append(f"unknown building/floor {k[0]!r}/{k[1]} (trained: "
                          + (f"floors {sorted(f for kb, f in known if kb == k[0])} of "
                             f"{k[0]!r})" if b in trained else
                             f"buildings {', '.join(map(repr, trained))})"))
        else:
            keys.append(k)
            reason.append(None)
    return keys, source, reason

"""The building/floor classifier and the shared prediction bookkeeping (reference grids:
:func:`fpkit.buildings.reference_grid`)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from fpkit.estimator import Estimator
from fpkit.localize.data import FingerprintSet, LocalizeError, floor_codes

FloorKey = tuple[str, int]


NO_READINGS = "no readings: the fingerprint heard no access point"


def reading_counts(test: FingerprintSet) -> np.ndarray:
    """Readings per fingerprint of ``test``, in ``meta`` order (n,)."""
    per = test.rss.groupby("fp_id").size()
    return per.reindex(test.meta["fp_id"].to_numpy()).fillna(0).to_numpy(np.int64)


def floor_keys(meta: pd.DataFrame) -> list[FloorKey | None]:
    """Each fingerprint's ``(building_id, floor)``, None without both (one per row of
    ``meta``; :func:`~fpkit.localize.data.floor_codes` as a list)."""
    fc = floor_codes(meta)
    return [None if c < 0 else fc.keys[c] for c in fc.codes]


def rss_offsets(fs: FingerprintSet, bssids: list[str], fill_dbm: float):
    """``rss - fill_dbm`` of ``fs`` over ``bssids`` as a CSR matrix, fingerprints (in
    ``meta`` order) x APs, dB; zero where the AP was not heard or is not in ``bssids``. A
    reading given twice counts once (the last one, as :meth:`FingerprintSet.matrix` keeps
    it)."""
    from scipy import sparse
    row = pd.Index(fs.meta["fp_id"]).get_indexer(fs.rss["fp_id"])
    col = pd.Index(bssids).get_indexer(fs.rss["bssid"])
    ok = (row >= 0) & (col >= 0)
    width = max(len(bssids), 1)
    flat = row[ok].astype(np.int64) * width + col[ok]
    v = fs.rss["rss_dbm"].to_numpy(float)[ok] - fill_dbm
    last = len(flat) - 1 - np.unique(flat[::-1], return_index=True)[1]
    flat, v = flat[last], v[last]
    return sparse.csr_matrix((v, (flat // width, flat % width)), shape=(len(fs), len(bssids)))


# neighbour consensus of floor posteriors (:func:`smooth_floor_posteriors`)
NEIGHBOUR_FILL_DBM = -105.0      # an unheard AP in the neighbour search: below any reading
CONSENSUS_ITERATIONS = 3


def smooth_floor_posteriors(log_lik: np.ndarray, features, *, k: int = 10,
                            coupling: float = 1.0, scale_db: float = 100.0,
                            temperature: float = 1.0,
                            iterations: int = CONSENSUS_ITERATIONS) -> np.ndarray:
    """Floor posteriors of a set of fingerprints that agree with their neighbours'.

    Fingerprints that read alike were most likely taken on the same floor: a phone's scans
    at one spot, or at spots a few metres apart. Each fingerprint's floor is a node of a
    Potts-model Markov random field over the set: its own evidence is the tempered
    likelihood ``log_lik / temperature`` (uniform prior over floors), and it is coupled to
    its ``k`` nearest fingerprints in RSS space (Euclidean over ``features``) with weight
    ``coupling * exp(-d^2 / 2 scale_db^2)`` (the k-nearest-neighbour graph is not
    symmetric: i listens to its neighbours whether or not they list i). Mean-field
    inference, ``iterations`` rounds from the uncoupled posteriors ``q_i``::

        log q_i(f) = log_lik_i(f) / temperature + sum_j w_ij q_j(f) - log Z_i

    A fingerprint with no close neighbour (weights near 0) keeps its own posterior, so the
    consensus fades as the set thins out; ``k = 0`` or ``coupling = 0`` turns it off.

    Parameters
    ----------
    log_lik : (n, n_floors) array
        ``ln p(o_i | floor)``, nats; ``-inf`` for a floor that cannot explain a fingerprint.
        A row with no finite entry is a uniform posterior.
    features : (n, n_aps) array or sparse matrix
        The fingerprints' readings, dB above a common floor (e.g. :func:`rss_offsets` at
        :data:`NEIGHBOUR_FILL_DBM`), 0 where unheard.
    k : int
        Neighbours per fingerprint (fewer when the set is smaller).
    coupling : float
        Weight of a neighbour at distance 0, nats per unit of its posterior.
    scale_db : float
        Scale of the neighbour weight's decay with the RSS-space distance, dB.
    temperature : float
        Divisor of the log-likelihood (independent APs overcount the evidence).

    Returns
    -------
    (n, n_floors) array
        Normalised log posteriors, nats.
    """
    from scipy.special import log_softmax
    L = np.asarray(log_lik, float) / float(temperature)
    dead = ~np.isfinite(L).any(axis=1)
    L[dead] = 0.0
    L = log_softmax(L, axis=1)
    n = len(L)
    k = min(int(k), n - 1)
    if k <= 0 or coupling == 0 or iterations <= 0 or features.shape[1] == 0:
        return L
    from sklearn.neighbors import NearestNeighbors
    dist, ind = NearestNeighbors(n_neighbors=k).fit(features).kneighbors()
    w = float(coupling) * np.exp(-0.5 * (dist / float(scale_db)) ** 2)
    out = L
    for _ in range(iterations):
        q = np.exp(out)
        out = log_softmax(L + np.einsum("nk,nkf->nf", w, q[ind]), axis=1)
    return out


CLASSIFIER_FILL_DBM = -100.0     # the floor classifier's unheard level (FloorClassifier)


def classifier_piece(part: FingerprintSet, fill_dbm: float = CLASSIFIER_FILL_DBM
                     ) -> tuple[list[str], object]:
    """One floor's rows of a :class:`FloorClassifier`'s training matrix, built where the
    floor is: its APs (sorted) and ``rss - fill_dbm`` over them (:func:`rss_offsets`, CSR,
    ``part``'s fingerprints in ``meta`` order); :meth:`FloorClassifier.fit_pieces` joins
    the floors' pieces."""
    bssids = sorted(part.rss["bssid"].unique())
    return bssids, rss_offsets(part, bssids, fill_dbm)


#: A fitted :class:`FloorClassifier`'s arrays that a classifier of stored pieces joins on use.
_JOINED = ("X_", "y_", "bssids_", "clf_")


class FloorClassifier(Estimator):
    """Building and floor of a fingerprint: k nearest training fingerprints in RSS space
    (Euclidean over the union of training APs, unheard at ``fill_dbm``), majority vote.

    Fitted: ``bssids_`` (the APs, columns of ``X_``), ``labels_`` (the floors), ``X_``
    (training fingerprints x APs, dBm), ``y_`` (each training fingerprint's index into
    ``labels_``); the neighbour search is rebuilt from them (:meth:`fit_arrays`), so a saved
    model holds only these arrays."""

    def __init__(self, k: int = 3, fill_dbm: float = CLASSIFIER_FILL_DBM):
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

    def fit_pieces(self, pieces: list[tuple[np.ndarray, FloorKey, object]]
                   ) -> "FloorClassifier":
        """Fit from each floor's rows of the training matrix, built where the floor's
        readings are (:func:`classifier_piece`, at this classifier's ``fill_dbm``):
        ``(rows, key, piece)`` per floor, ``rows`` the floor's fingerprints' positions in
        the whole training set (None: kept by a stored piece). The same classifier as
        :meth:`fit` of those floors' fingerprints (the same matrix, bit for bit, its rows
        in the training set's order), without their readings in one place.

        A piece is ``(bssids, X)`` or an object whose ``piece()`` reads it as ``(bssids,
        X, rows)`` (a floor's part file: :meth:`~fpkit.localize.model_file.StoredFloor.
        piece`). Given such pieces the matrix is joined only when first needed
        (:meth:`predict`, :meth:`rank`, ``X_``, ...; :attr:`joined` says whether it is): a
        model whose floors are given in the test data, or ranked by their likelihood, never
        holds it."""
        if not pieces:
            raise LocalizeError("no training fingerprint has a building and floor")
        self.labels_ = sorted(tuple(key) for _, key, _ in pieces)
        if any(hasattr(p, "piece") for _, _, p in pieces):
            self.__dict__["_pending"] = list(pieces)
            for name in _JOINED:
                self.__dict__.pop(name, None)
            return self
        return self._join(pieces)

    @property
    def joined(self) -> bool:
        """Whether the training matrix is here (False: still in the floors' parts, joined on
        first use)."""
        return self.stored_pieces is None and "X_" in self.__dict__

    @property
    def stored_pieces(self) -> list | None:
        """The ``(rows, key, piece)`` of :meth:`fit_pieces` still to be joined (None:
        joined, or fitted otherwise)."""
        return self.__dict__.get("_pending")

    def __getattr__(self, name: str):
        # the fitted arrays of a classifier fitted from stored pieces, joined on first use
        pending = self.__dict__.get("_pending")
        if name in _JOINED and pending is not None:
            self.__dict__["_pending"] = None
            self._join(pending)
            return self.__dict__[name]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def _join(self, pieces: list) -> "FloorClassifier":
        from scipy import sparse
        labels = sorted(tuple(key) for _, key, _ in pieces)
        index = {k: i for i, k in enumerate(labels)}
        read = []
        for rows, key, p in pieces:
            got = p.piece() if hasattr(p, "piece") else p
            if rows is None and len(got) > 2:      # a stored piece keeps its rows
                rows = got[2]
            if rows is None:
                raise LocalizeError(f"floor {key[0]}/{key[1]}: its classifier rows have no "
                                    "positions in the training set")
            read.append((rows, key, (got[0], got[1])))
        pieces = read
        bssids = sorted(set().union(*(p[0] for _, _, p in pieces)))
        at = pd.Index(bssids)
        blocks, ys = [], []
        for _, key, (cols, X) in pieces:
            X = sparse.csr_matrix(X)
            # a floor's columns in the union's order: sorted into sorted, so every row's
            # entries stay in column order
            where = at.get_indexer(cols) if len(cols) else np.zeros(0, np.int64)
            blocks.append(sparse.csr_matrix((X.data, where[X.indices], X.indptr),
                                            shape=(X.shape[0], len(bssids))))
            ys.append(np.full(X.shape[0], index[tuple(key)], np.int64))
        rows = np.concatenate([np.asarray(r, np.int64) for r, _, _ in pieces])
        order = np.argsort(rows, kind="stable")       # the training set's order
        X = sparse.vstack(blocks, format="csr")[order]
        y = np.concatenate(ys)[order]
        return self.fit_arrays(X, y, labels, bssids)

    def _offsets(self, fs: FingerprintSet, bssids: list[str]):
        """``rss - fill_dbm`` of ``fs`` over ``bssids`` (:func:`rss_offsets`)."""
        return rss_offsets(fs, bssids, self.fill_dbm)

    def fit_arrays(self, X, y: np.ndarray, labels: list[FloorKey],
                   bssids: list[str]) -> "FloorClassifier":
        """Fit on a training matrix ``X`` (fingerprints x ``bssids``: sparse ``rss -
        fill_dbm`` as :meth:`fit` builds it, or dense dBm with unheard at ``fill_dbm``, as
        models saved before it held) and label indices ``y`` into ``labels``."""
        from scipy import sparse
        from sklearn.neighbors import KNeighborsClassifier
        if not sparse.issparse(X):
            X = sparse.csr_matrix(np.asarray(X, float) - self.fill_dbm)
        self.__dict__.pop("_pending", None)
        self.X_, self.y_ = X.tocsr(), np.asarray(y)
        self.labels_ = [tuple(k) for k in labels]
        self.bssids_ = list(bssids)
        self.clf_ = KNeighborsClassifier(n_neighbors=min(self.k, len(self.y_)))
        self.clf_.fit(self.X_, self.y_)
        # scikit-learn keeps its own copy of a sparse X: hold that one, not two (the same
        # values; a city's classifier is among the largest arrays a fit keeps)
        kept = getattr(self.clf_, "_fit_X", None)
        if sparse.issparse(kept) and kept.shape == self.X_.shape and kept.nnz == self.X_.nnz:
            self.X_ = kept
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

"""``fpkit localize``: fit (or load) a localizer, locate a test file, write and summarise."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from fpkit.localize.data import FingerprintSet, LocalizeError, load_training, read_test
from fpkit.localize.evaluate import error_table, format_error_table, summarize
from fpkit.localize.methods import DEFAULT, LOCALIZERS, WARM_UP, localizer
from fpkit.localize.model_file import check_model_target
from fpkit.outputs import PREDICTIONS_MARK, check_predictions_out


@dataclass
class LocalizeResult:
    predictions: pd.DataFrame
    out: Path | None
    figure: Path | None
    table: pd.DataFrame | None
    seconds: dict = field(default_factory=dict)
    method: str = DEFAULT

    def summary(self) -> str:
        p = self.predictions
        located = p["x_m"].notna()
        lines = [f"located {int(located.sum())} of {len(p)} test fingerprints with "
                 f"{self.method} (fit {self.seconds.get('fit', 0):.1f} s, predict "
                 f"{self.seconds.get('predict', 0):.2f} s)"]
        for why, n in p.loc[~located, "reason"].value_counts().items():
            lines.append(f"  not located ({n}): {why}")
        n_pred = int((p["floor_source"] == "predicted").sum())
        if n_pred:
            lines.append(f"  building/floor predicted for {n_pred} fingerprints")
        if self.table is not None:
            s = summarize(p["error_m"])
            lines += [f"error: mean {s['mean_m']:.2f} m, median {s['median_m']:.2f} m, 80th "
                      f"percentile {s['p80_m']:.2f} m (n={s['n']})", "",
                      "Table 6.7 (m):", format_error_table(self.table)]
        if self.out:
            lines.append(f"\npredictions: {self.out}")
        if self.figure:
            lines.append(f"error CDF: {self.figure}")
        return "\n".join(lines)


def write_predictions(pred: pd.DataFrame, out: Path, *, overwrite: bool = False) -> Path:
    """Write predictions as parquet; never replaces a file fpkit did not write (or, without
    ``overwrite``, any file)."""
    out = check_predictions_out(out, overwrite=overwrite, error=LocalizeError)
    table = pa.Table.from_pandas(pred, preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                           b"fpkit": PREDICTIONS_MARK})
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, out)
    return out


def localize(test: str | os.PathLike, *, train: str | os.PathLike | None = None,
             model: str | os.PathLike | None = None, out: str | os.PathLike | None = None,
             method: str = DEFAULT, calibrate: bool = True, calibration: str | None = None,
             save_model: str | os.PathLike | None = None, overwrite: bool = False,
             figure: bool = True, valid_only: bool = True, seed: int = 0,
             progress: bool | None = False, engine=None) -> LocalizeResult:
    """Locate the fingerprints of ``test`` (see :func:`fpkit.localize.read_test`).

    Either ``model`` (a file from ``GPLocalizer.save``) or ``train`` (a processed dataset) gives
    the model. Writes ``out`` (parquet) and, when the test has truth, ``<out>-cdf.png``.
    ``calibration`` (``"device"`` or ``"fingerprint"``; None: the model's own, ``"device"`` for
    a new one) chooses how the GP's device transform is shared. ``engine`` (an open
    :class:`~fpkit.engine.Engine` or a name, :func:`fpkit.engine.open_engine`) says where the
    floors are fitted and located (the same predictions on any engine). ``test`` is read
    before the fit, so that a file that cannot be read is refused before the work.
    """
    if model is None and train is None:
        raise LocalizeError("give a training dataset (--train) or a fitted model (--model)")
    spec = localizer(method)
    # refused before the work, not after
    if out:
        check_predictions_out(out, overwrite=overwrite, error=LocalizeError)
    if save_model is not None and spec.saves_models:
        check_model_target(save_model)
    from fpkit.engine import open_engine
    with open_engine(engine, warm_up=WARM_UP) as eng:   # where floors are fitted and located
        return _localize(test, train, model, out, spec=spec, method=method,
                         calibrate=calibrate, calibration=calibration, save_model=save_model,
                         overwrite=overwrite, figure=figure, valid_only=valid_only, seed=seed,
                         progress=progress, engine=eng)


def _localize(test, train, model, out, *, spec, method, calibrate, calibration, save_model,
              overwrite, figure, valid_only, seed, progress, engine) -> LocalizeResult:
    import time
    t0 = time.perf_counter()
    floor_dir = None
    if model is not None:
        if not spec.saves_models:
            raise LocalizeError(f"--model holds a saved model; --method {method} keeps none, "
                                "so it needs --train")
        # the test file first: when it names every fingerprint's building, only those
        # buildings' floors are read from the model file
        from fpkit.localize.model_file import header_buildings, read_header
        ts, t_read = _read_test_timed(test, header_buildings(read_header(model)))
        named = ts.meta["building_id"]          # None where the test file names no building
        need = None if named.isna().any() else set(named.astype(str))
        loc = spec.cls.load(model, buildings=need)
        buildings = loc.buildings_
    else:
        # the readings left in the dataset: each fit unit reads its own floor's
        tr, buildings = load_training(train, valid_only=valid_only, readings="auto")
        # the test file before the fit: a file that cannot be read is refused at once, not
        # after minutes of fitting (its time counted in predict's)
        ts, t_read = _read_test_timed(test, buildings)
        floor_dir = _floor_dir(spec, engine, save_model, out)
        fit_kw = {} if floor_dir is None else {"floor_dir": floor_dir.path}
        try:
            loc = spec.cls(seed=seed).fit(tr, buildings, progress=progress, engine=engine,
                                          **fit_kw)
        except BaseException:
            if floor_dir is not None:
                floor_dir.clean()
            raise
        del tr                   # the model keeps what it needs; predict runs without it
    try:
        return _predict_and_write(loc, ts, out, t0, t_read, spec=spec,
                                  method=method, calibrate=calibrate, calibration=calibration,
                                  save_model=save_model, overwrite=overwrite, figure=figure,
                                  progress=progress, engine=engine)
    finally:
        if floor_dir is not None:
            floor_dir.clean()


def _read_test_timed(test, buildings) -> tuple[FingerprintSet, float]:
    """:func:`read_test`, and the seconds it took (counted in predict's)."""
    import time
    t = time.perf_counter()
    ts = read_test(test, buildings)
    return ts, time.perf_counter() - t


@dataclass
class _FloorDir:
    """Where the workers write the floor models they fit: a new folder of the model
    directory being saved (kept if the save adopts it), or a temporary one."""

    path: Path
    model: Path | None

    def clean(self) -> None:
        """Remove the folder unless a saved model refers to it."""
        import shutil

        from fpkit.localize.model_file import HEADER_FILE, read_header
        if self.model is not None and (self.model / HEADER_FILE).exists() and \
                read_header(self.model).get("parts") == self.path.name:
            return
        shutil.rmtree(self.path, ignore_errors=True)


def _floor_dir(spec, engine, save_model, out) -> _FloorDir | None:
    """A folder for the floor models when the floors are fitted elsewhere (a Dask engine),
    so that the models stay there (None: here, in memory). Saving a model directory, its
    new parts folder; otherwise a temporary folder beside the predictions (``out``; a
    cluster's workers must reach it) or in the system's temporary folder."""
    import tempfile

    from fpkit.localize.model_file import is_directory_model, new_floor_dir
    if not spec.saves_models or engine.name == "local":
        return None
    if save_model is not None and is_directory_model(save_model):
        return _FloorDir(new_floor_dir(save_model), Path(save_model))
    where = Path(out).resolve().parent if out else None
    if where is not None:
        where.mkdir(parents=True, exist_ok=True)
    return _FloorDir(Path(tempfile.mkdtemp(prefix=".fpkit-floors-", dir=where)), None)


def _predict_and_write(loc, ts, out, t0, t_read, *, spec, method, calibrate,
                       calibration, save_model, overwrite, figure, progress,
                       engine) -> LocalizeResult:
    import time
    if hasattr(loc, "calibrated"):
        # prediction-time settings: the same for a fitted and a loaded model
        loc.calibrated(calibrate, calibration)
    t1 = time.perf_counter()
    pred = loc.predict(ts, progress=progress, engine=engine)
    if "device_model" in ts.meta:
        pred["device_model"] = ts.meta["device_model"].to_numpy()
    t2 = time.perf_counter()
    if save_model is not None:
        if not spec.saves_models:
            savers = ", ".join(n for n, sp in LOCALIZERS.items() if sp.saves_models)
            raise LocalizeError(f"--method {method} keeps no model to save (--save-model "
                                f"with --method {savers})")
        loc.save(save_model)
    outp = write_predictions(pred, Path(out), overwrite=overwrite) if out else None
    table = fig = None
    name = loc.describe()
    if "error_m" in pred and pred["error_m"].notna().any():
        table = error_table(pred, ts.meta["device_model"].fillna("unknown").to_numpy())
        if figure and outp is not None:
            fig = outp.with_name(outp.stem + "-cdf.png")
            from fpkit import plotting
            cal = getattr(getattr(loc, "gp_", loc), "calibration", None)
            uncal = " (uncal.)" if cal is not None and not cal.enabled else ""
            plotting.save(plotting.error_cdf_plot({f"{method}{uncal}":
                                                   pred["error_m"].to_numpy()}), fig)
    return LocalizeResult(pred, outp, fig, table, {"fit": t1 - t0 - t_read,
                                                     "predict": t2 - t1 + t_read}, name)

"""The engines (fpkit.engine): the local engine and a 2-worker local Dask cluster give the same
tables, numbers and files on a small multi-building (multi-site) campaign, stage by stage."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fpkit.engine import EngineError, LocalEngine, open_engine
from fpkit.errors import FpkitError
from fpkit.io import dataset as dsio
from fpkit.sim import SimConfig, simulate
from fpkit.survey.batch import dataset_floors

SMALL_CITY = SimConfig(n_sites=2, n_buildings=2, floors_min=2, floors_max=3, n_teaching=3,
                       n_poster=14, poster_uploading=6, test_spots_per_floor=4)
# columns that record when a run happened, not what it computed
WHEN = ("ingested_at_ms", "quarantined_at_ms")


def _square(x):
    return x * x


def _fail_on_three(x):
    if x == 3:
        raise FpkitError(f"unit {x} is bad")
    return x


# ------------------------------------------------------------------ the engine API, no Dask


def _where(_=None):
    from fpkit.engine import unit_place
    return unit_place()


def test_local_engine_maps_in_order_and_imap_is_lazy():
    eng = LocalEngine()
    assert eng.map(_square, [3, 1, 2]) == [9, 1, 4]
    seen = []
    it = eng.imap(lambda x: seen.append(x) or x, iter([1, 2, 3]))
    assert seen == []
    assert next(it) == 1 and seen == [1]


def test_map_with_costs_keeps_the_items_order():
    eng = LocalEngine()
    assert eng.map(_square, [3, 1, 2], cost=[1, 5, 2]) == [9, 1, 4]


def test_batched_map_cuts_consecutive_runs_of_equal_cost_and_keeps_the_order():
    from fpkit.engine import equal_cost_runs

    class Wide(LocalEngine):           # a local engine that says it has two workers
        workers = 2
    assert [list(r) for r in equal_cost_runs(6, None, 3)] == [[0, 1], [2, 3], [4, 5]]
    assert [list(r) for r in equal_cost_runs(5, [10, 1, 1, 1, 7], 2)] == [[0], [1, 2, 3, 4]]
    items = list(range(40))
    want = [i * i for i in items]
    for eng in (LocalEngine(), Wide()):
        assert eng.map(_square, items, batch=True) == want
        assert eng.map(_square, items, batch=True, cost=[(i * 7) % 11 for i in items]) == want
    assert LocalEngine().run_on_workers(lambda: 7) == {"local": 7}
    from fpkit.engine import unit_place
    assert unit_place() is None            # not in a worker


def test_open_engine_names_and_errors():
    assert open_engine("local").name == "local"
    assert open_engine(None).name == "local"
    with pytest.raises(EngineError, match="unknown engine 'spark'"):
        open_engine("spark")
    with pytest.raises(EngineError, match="--workers needs --engine dask"):
        open_engine("local", workers=2)
    inner = LocalEngine()
    with open_engine(inner) as eng:        # a caller's engine is used, not closed
        assert eng.map(_square, [2]) == [4]


def test_missing_dask_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)     # as if not installed
    with pytest.raises(EngineError, match=r'pip install "fpkit\[dask\]"'):
        open_engine("dask", workers=2)


def test_cli_refuses_workers_without_the_dask_engine(tmp_path):
    from fpkit.cli import main
    assert main(["process", str(tmp_path / "nowhere"), "--workers", "2"]) == 2


@pytest.mark.slow
def test_plan_survey_all_floors_from_the_command_line(demo_dataset, tmp_path, capsys):
    from fpkit.cli import main
    out = tmp_path / "plans"
    args = ["--quiet", "plan-survey", str(demo_dataset.ds), "--all-floors", "--building", "ENG",
            "--budget", "30", "--spacing", "5", "--population", "10", "--generations", "2",
            "--out", str(out)]
    assert main(args) == 0
    table = pd.read_parquet(out / "floors.parquet")
    assert table["building_id"].eq("ENG").all() and table["error"].isna().all()
    assert sorted(table["floor"]) == [f for _, f in dataset_floors(demo_dataset.ds, "ENG")]
    assert all((out / f / "plan.json").is_file() for f in table["folder"])
    assert "floors planned" in capsys.readouterr().out
    assert main(args) == 2                          # an earlier batch: only with --overwrite
    assert main(args + ["--overwrite"]) == 0
    assert main(["plan-survey", str(demo_dataset.ds), "--building", "ENG", "--floor", "1",
                 "--budget", "30", "--out", str(tmp_path / "one"), "--engine", "dask"]) == 2
    assert main(["plan-survey", str(demo_dataset.ds), "--all-floors", "--floor", "1",
                 "--budget", "30", "--out", str(tmp_path / "x")]) == 2


def test_local_engine_imports_no_dask(tmp_path):
    code = ("import sys; from fpkit.engine import open_engine\n"
            "with open_engine('local') as e: e.map(abs, [-1])\n"
            "print('distributed' in sys.modules or 'dask' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"


def test_units_run_with_one_blas_thread_and_restore_the_callers():
    from threadpoolctl import threadpool_info

    def blas_threads(_):
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
    before = blas_threads(None)
    assert set(LocalEngine().map(blas_threads, [0])[0]) <= {1}
    assert blas_threads(None) == before


# ------------------------------------------------------------------ Dask: same results

dask_distributed = pytest.importorskip("distributed", reason="the Dask extra is not installed")


@pytest.fixture(scope="module")
def dask_engine():
    eng = open_engine("dask", workers=2)
    yield eng
    eng.close()


@pytest.fixture(scope="module")
def city(tmp_path_factory):
    """A small city simulated by the local engine: 2 sites x 2 buildings."""
    out = tmp_path_factory.mktemp("city") / "campaign"
    simulate(out, SMALL_CITY)
    return out


def _frame(ds: Path, name: str) -> pd.DataFrame:
    return dsio.read_table(ds, name).drop(columns=[c for c in WHEN if c], errors="ignore")


def _same_tables(a: Path, b: Path, names) -> None:
    for name in names:
        x, y = _frame(a, name), _frame(b, name)
        assert len(x), f"{name} is empty: the comparison would prove nothing"
        pd.testing.assert_frame_equal(x, y, check_exact=True, obj=name)


@pytest.mark.slow
def test_dask_engine_maps_in_order_and_passes_errors_through(dask_engine):
    assert dask_engine.workers == 2
    assert dask_engine.map(_square, list(range(20)), window=3) == [i * i for i in range(20)]
    # costliest first on the cluster, results still in the items' order
    cost = [(i * 7) % 11 for i in range(20)]
    assert dask_engine.map(_square, list(range(20)), cost=cost) == [i * i for i in range(20)]
    with pytest.raises(FpkitError, match="unit 3 is bad"):
        dask_engine.map(_fail_on_three, [1, 2, 3, 4])
    # many small items in a few units, the same results in order
    assert dask_engine.map(_square, list(range(50)), batch=True) == [i * i for i in range(50)]
    # a unit sent where an earlier one ran runs there
    where = dask_engine.map(_where, [0, 1, 2, 3])
    assert set(where) <= set(dask_engine.client.scheduler_info()["workers"])
    back = [where[1], where[0]] * 3
    assert dask_engine.map(_where, list(range(6)), places=back) == back
    pids = dask_engine.run_on_workers(os.getpid)            # once in each worker
    assert sorted(pids) == sorted(set(where)) and len(set(pids.values())) == 2


@pytest.mark.slow
def test_localize_on_dask_keeps_the_floor_models_in_the_saved_directory(city, tmp_path,
                                                                        dask_engine):
    """fpkit localize on a cluster: the workers write the floor parts into the --save-model
    directory (adopted by the saved model), or into a temporary folder beside the
    predictions that is removed after; the predictions are the local engine's."""
    from fpkit.io.ingestion import ingest
    from fpkit.localize.model_file import read_header
    from fpkit.localize.run import localize
    from fpkit.processing import process
    ds = tmp_path / "ds"
    ingest([city / "uploads"], ds, progress=False, site=city / "site.geojson",
           participants=city / "participants.csv", config=city / "campaign.toml")
    process(ds, progress=False)
    test = city / "test.parquet"
    here = localize(test, train=ds, out=tmp_path / "local.parquet", figure=False)
    out = tmp_path / "preds"
    there = localize(test, train=ds, out=out / "dask.parquet", figure=False,
                     save_model=tmp_path / "model", engine=dask_engine)
    pd.testing.assert_frame_equal(here.predictions, there.predictions, check_exact=True)
    h = read_header(tmp_path / "model")
    # one GP part and one WKNN part per floor, as the workers wrote them; the classifier's
    # rows in the GP's parts
    parts = sorted(p.name for p in (tmp_path / "model" / h["parts"]).iterdir())
    assert len(h["floors"]) >= 6 and parts == sorted(
        [f"{i:05d}.npz" for i in range(len(h["floors"]))]
        + [f"w{i:05d}.npz" for i in range(len(h["wknn"]["floors"]))])
    assert h["classifier"]["in_parts"] and all("part" in f for f in h["wknn"]["floors"])
    assert sorted(p.name for p in (tmp_path / "model").iterdir()) == sorted(
        ["model.json", h["parts"], h["shared"]])
    again = localize(test, model=tmp_path / "model", out=out / "again.parquet", figure=False,
                     engine=dask_engine)
    pd.testing.assert_frame_equal(here.predictions, again.predictions, check_exact=True)
    # without --save-model: a temporary folder of parts beside the predictions, removed after
    temp = localize(test, train=ds, out=out / "temp.parquet", figure=False,
                    engine=dask_engine)
    pd.testing.assert_frame_equal(here.predictions, temp.predictions, check_exact=True)
    assert sorted(p.name for p in out.iterdir()) == ["again.parquet", "dask.parquet",
                                                      "temp.parquet"]


@pytest.mark.slow
def test_a_cluster_that_lost_every_worker_is_a_clear_error_not_a_hang(monkeypatch):
    import time

    import fpkit.engine as engine
    monkeypatch.setattr(engine, "POLL_S", 0.5)
    monkeypatch.setattr(engine, "NO_WORKERS_S", 2.0)
    with open_engine("dask", workers=1) as eng:
        assert eng.map(_square, [1, 2, 3]) == [1, 4, 9]  # after the worker's warm-up
        assert not eng._warm
        # a worker that stops cleanly (as one does when the scheduler forgets it) takes its
        # nanny with it: nothing restarts it
        eng._cluster.scale(0)
        t = time.monotonic()
        while eng.client.scheduler_info()["workers"] and time.monotonic() - t < 20:
            time.sleep(0.1)
        assert not eng.client.scheduler_info()["workers"]
        t = time.monotonic()
        with pytest.raises(EngineError, match="every worker of the local Dask cluster has "
                                              "stopped"):
            eng.map(_square, [4])
        assert time.monotonic() - t < 30


def _imported(names):
    import sys
    return {n: n in sys.modules for n in names}


@pytest.mark.slow
def test_a_local_cluster_starts_behind_the_caller_and_warms_up_what_it_is_told():
    """The cluster starts while the caller goes on; its first use waits for it, and its
    workers imported the ``warm_up`` modules (and not the others) before their first unit."""
    from fpkit.localize.methods import WARM_UP
    with open_engine("dask", workers=1, warm_up=WARM_UP) as eng:
        assert eng.map(_square, [1, 2]) == [1, 4]
        (got,) = eng.run_on_workers(partial(_imported, ("fpkit.localize.gp_localizer",
                                                        "fpkit.localize.wknn", "scipy.signal",
                                                        "sklearn"))).values()
    assert got == {"fpkit.localize.gp_localizer": True, "fpkit.localize.wknn": True,
                   "scipy.signal": False, "sklearn": False}


@pytest.mark.slow
def test_a_local_cluster_that_cannot_start_is_a_clear_error_at_its_first_use():
    from fpkit.engine import DaskEngine
    eng = DaskEngine(workers=1, memory_limit="no such size")   # returns before the start
    with pytest.raises(EngineError, match="the local Dask cluster did not start: .*no ?such"
                                          " ?size"):
        eng.map(_square, [1])
    eng.close()                     # nothing to close, no second error


@pytest.mark.slow
def test_unreachable_scheduler_is_a_clear_error():
    from fpkit.engine import DaskEngine
    with pytest.raises(EngineError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        DaskEngine(scheduler="tcp://127.0.0.1:9", timeout="2s")


@pytest.mark.slow
def test_simulated_city_is_the_same_on_dask(city, tmp_path, dask_engine):
    simulate(tmp_path / "c", SMALL_CITY, engine=dask_engine)
    files = sorted(p.relative_to(city) for p in city.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "c") for p in (tmp_path / "c").rglob("*")
                           if p.is_file())
    buildings = {p.parts[1] for p in files if p.parts[0] == "uploads"}
    assert buildings == {"S001-ENG", "S001-SCI", "S002-ENG", "S002-SCI"}
    for rel in files:
        a, b = city / rel, tmp_path / "c" / rel
        if rel.suffix == ".parquet":
            pd.testing.assert_frame_equal(pd.read_parquet(a), pd.read_parquet(b), check_exact=True)
        else:
            assert a.read_bytes() == b.read_bytes(), rel


@pytest.mark.slow
def test_every_stage_gives_the_same_tables_on_dask(city, tmp_path, dask_engine):
    from fpkit.io.ingestion import ingest
    from fpkit.localize.blend import BlendLocalizer
    from fpkit.localize.data import FingerprintSet, load_training, read_test
    from fpkit.localize.model_file import StoredFloor, new_floor_dir, read_header
    from fpkit.localize.wknn import WKNNLocalizer
    from fpkit.processing import process
    from fpkit.scores import score_dataset
    from fpkit.survey.batch import plan_floors
    from fpkit.survey.request import SurveyRequest

    side = dict(site=city / "site.geojson", participants=city / "participants.csv",
                config=city / "campaign.toml")
    runs, settings, preds = {}, {}, {}
    for name, eng in (("local", "local"), ("dask", dask_engine)):
        ds = tmp_path / name
        rep = ingest([city / "uploads"], ds, progress=False, engine=eng, **side)
        assert rep.new_submissions > 100
        process(ds, progress=False, engine=eng)
        score_dataset(ds, variant="awarded", write=True, engine=eng)
        score_dataset(ds, write=True, engine=eng)
        tr, buildings = load_training(ds)
        # on Dask, the workers write the floor models into a model directory's parts and
        # the predict units read them there: only the index comes back
        parts = new_floor_dir(tmp_path / "model") if name == "dask" else None
        model = BlendLocalizer().fit(tr, buildings, engine=eng, floor_dir=parts)
        knn = WKNNLocalizer().fit(tr, buildings, engine=eng)
        test = read_test(city / "test.parquet", buildings)
        # with the floors hidden, every floor scores every fingerprint, floor by floor
        hidden = FingerprintSet(test.meta.assign(building_id=None,
                                                 floor=pd.array([pd.NA] * len(test),
                                                                dtype="Int32")), test.rss)
        preds[name] = (model.predict(test, engine=eng), knn.predict(test, engine=eng),
                       model.predict(hidden, engine=eng))
        if parts is not None:
            floors = model.gp_.floors_.values()
            assert all(isinstance(f, StoredFloor) and not f.loaded for f in floors)
            assert sorted(p.name for p in parts.iterdir()) == sorted(
                [f"{i:05d}.npz" for i in range(len(floors))]
                + [f"w{i:05d}.npz" for i in range(len(model.wknn_.floors_))])
            saved = BlendLocalizer.load(model.save(tmp_path / "model"), buildings=["S001-ENG"])
            assert read_header(tmp_path / "model")["parts"] == parts.name   # adopted
            assert {k[0] for k in saved.gp_.floors_} == {"S001-ENG"}
            on = (test.meta["building_id"] == "S001-ENG").to_numpy()
            pd.testing.assert_frame_equal(
                saved.predict(test.subset(on), engine=eng),
                model.predict(test.subset(on), engine=eng), check_exact=True)
        plans = plan_floors(SurveyRequest(dataset=ds, budget_m=40.0, spacing_m=5.0,
                                          generations=5, population=20),
                            tmp_path / f"plans-{name}", engine=eng,
                            floors=[("S001-ENG", 1), ("S002-SCI", 2), ("NOWHERE", 1)])
        runs[name] = (ds, rep, model, plans)
        settings[name] = (knn.k_, knn.weights_, knn.representation_, knn.unheard_dbm_,
                          knn.cv_error_)

    (a, ra, ma, pa_), (b, rb, mb, pb) = runs["local"], runs["dask"]
    assert settings["local"] == settings["dask"]
    assert dataclasses.replace(ra, seconds=0, dataset=None) == \
        dataclasses.replace(rb, seconds=0, dataset=None)
    _same_tables(a, b, ("submissions", "wifi", "imu", "phone_steps", "steps",
                        "reading_labels", "validity", "fingerprints", "fingerprint_rss",
                        "scores"))
    assert set(_frame(a, "submissions")["building_id"]) == {"S001-ENG", "S001-SCI",
                                                             "S002-ENG", "S002-SCI"}
    assert sorted(ma.gp_.floors_) == sorted(mb.gp_.floors_) and len(ma.gp_.floors_) >= 6
    for key, fa in ma.gp_.floors_.items():
        fb = mb.gp_.floors_[key]
        for field in ("grid_xy", "mu", "s2", "sf2", "mean", "lengthscale", "noise_ratio"):
            assert np.array_equal(np.asarray(getattr(fa, field)),
                                  np.asarray(getattr(fb, field))), (key, field)
    # the blend's WKNN, cross-validated on each engine: the same choice and error
    ca, cb = ma.wknn_, mb.wknn_
    assert (ca.k_, ca.weights_, ca.representation_, ca.unheard_dbm_, ca.cv_error_) == \
        (cb.k_, cb.weights_, cb.representation_, cb.unheard_dbm_, cb.cv_error_)
    # every test fingerprint located alike on either engine, each floor a unit
    for local, dask in zip(preds["local"], preds["dask"]):
        assert local["x_m"].notna().sum() > 20          # something to compare
        pd.testing.assert_frame_equal(local, dask, check_exact=True)
    assert (preds["local"][2]["floor_source"] == "predicted").all()
    cols = [c for c in pa_.columns if c != "seconds"]
    pd.testing.assert_frame_equal(pa_[cols], pb[cols], check_exact=True)
    # the floor that cannot be planned has its reason; the others have plans
    bad = pa_[pa_["building_id"] == "NOWHERE"].iloc[0]
    assert "unknown building 'NOWHERE'" in bad["error"] and pd.isna(bad["folder"])
    good = pa_[pa_["error"].isna()]
    assert len(good) == 2 and (good["gain_nats"] > 0).all()
    assert all((tmp_path / "plans-dask" / f / "plan.json").is_file() for f in good["folder"])
    assert pd.read_parquet(tmp_path / "plans-dask" / "floors.parquet").shape == pb.shape

"""The real campaign (../shared/data/mdcc): every upload reproduced exactly.

Counts from ../shared/data/README.md: 1,118 files decode, 18 are copies (1,100 submissions),
168,023 RSS readings in all files, 188 uploads carry no reading, 231 carry accelerometer samples,
421 carry step events.
"""

import glob
import os
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from fpkit.io import ingest, read_table
from fpkit.io.decode import submission_id
from fpkit.schema import DataPack
from tests.conftest import real_data

pytestmark = pytest.mark.realdata


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    root = real_data("mdcc", "FpData")
    site = real_data("mdcc", "building_dict.json")
    out = tmp_path_factory.mktemp("mdcc") / "ds"
    report = ingest([root], out, site=site)
    return root, out, report


def test_counts_match_the_data_readme(campaign):
    root, ds, r = campaign
    assert r.files == 1118 and r.records == 1118
    assert r.exit_code == 0 and not r.quarantined
    assert r.new_submissions == 1100 and r.duplicates_merged == 18
    subs = read_table(ds, "submissions")
    assert len(subs) == 1100 and subs.submission_id.is_unique
    assert subs.source_files.map(len).sum() == 1118
    assert (subs.server_flag == "erroneous").groupby(subs.server_flag.notna()).size()[True] > 0
    n_err_files = sum(1 for s in subs.source_files for f in s
                      if "/erroneous/" in f or f.endswith(".err"))
    assert n_err_files == 262
    assert (subs.missing_fields == "startLocation").sum() == 72
    # per file, not per submission: the README's counts include the copies
    per_file = subs.n_readings.to_numpy() * subs.source_files.map(len).to_numpy()
    assert per_file.sum() == 168_023
    w = subs.source_files.map(len)
    assert ((subs.n_readings == 0) * w).sum() == 188
    assert ((subs.n_phone_steps > 0) * w).sum() == 421
    imu = read_table(ds, "imu", columns=["submission_id", "sensor"])
    acc_ids = set(imu.submission_id[imu.sensor == "accelerometer"])
    assert w[subs.submission_id.isin(acc_ids)].sum() == 231


@pytest.mark.slow
def test_every_submission_equals_a_direct_parse(campaign):
    root, ds, _ = campaign
    subs = read_table(ds, "submissions").set_index("submission_id")
    wifi = read_table(ds, "wifi")
    imu = read_table(ds, "imu")
    steps = read_table(ds, "phone_steps")
    wifi_by = dict(list(wifi.groupby("submission_id", sort=False)))
    imu_by = dict(list(imu.groupby("submission_id", sort=False)))
    steps_by = dict(list(steps.groupby("submission_id", sort=False)))
    files = sorted(glob.glob(os.path.join(root, "**", "*.pbf*"), recursive=True))
    assert len(files) == 1118
    sensor_fields = {"accelerometer": "acceleration", "linear_acceleration": "linearAcc",
                     "gyroscope": "gyroscope", "magnetometer": "magnetic"}
    for f in files:
        m = DataPack.FromString(open(f, "rb").read())
        sid = submission_id(m.macID, m.startTime, m.collectMode, m.deviceBootTime)
        s = subs.loc[sid]
        assert f in s.source_files
        assert s.n_readings == len(m.rssItems) and s.n_phone_steps == len(m.stepEvents)
        w = wifi_by.get(sid)
        if len(m.rssItems):
            assert w.bssid.tolist() == [r.bssid for r in m.rssItems]
            assert w.rss_dbm.tolist() == [r.level for r in m.rssItems]
            assert w.t_boot_us.tolist() == [r.timestamp for r in m.rssItems]
            np.testing.assert_array_equal(
                w.t_ms.to_numpy(),
                m.deviceBootTime + np.array([r.timestamp for r in m.rssItems]) / 1000)
        else:
            assert w is None
        st = steps_by.get(sid)
        assert (0 if st is None else len(st)) == len(m.stepEvents)
        if len(m.stepEvents):
            assert st.t_boot_us.tolist() == list(m.stepEvents)
        i = imu_by.get(sid)
        counts = Counter() if i is None else Counter(i.sensor)
        for sensor, field in sensor_fields.items():
            assert counts[sensor] == len(getattr(m, field)), (f, sensor)
            if len(getattr(m, field)):
                sub = i[i.sensor == sensor]
                np.testing.assert_array_equal(
                    sub.x.to_numpy(), np.float32([v.x for v in getattr(m, field)]))
        assert counts["light"] == len(m.light)
        # labels and partitions
        if m.HasField("startLocation"):
            assert s.start_lat_deg == m.startLocation.latitude
        # the message's building, else its folder's (<building>/<floor>/...)
        folder = Path(os.path.relpath(f, root)).parts[0]
        assert s.building_id == (m.buildingName or folder), f


def test_folder_disagreements_are_kept(campaign):
    """The README's 82 files in a folder other than their building: 70 uploads that name no
    building (server folder ``0/``) and 12 copies of ITB floor-2 uploads under ``unlabeled/``."""
    _, ds, _ = campaign
    subs = read_table(ds, "submissions")
    no_name = subs[subs.building_id == "0"]
    assert len(no_name) == 70 and no_name.floor.isna().all()
    assert (no_name.server_flag == "erroneous").all()
    unlabeled = [f for s in subs.source_files for f in s if "/unlabeled/" in f]
    assert len(unlabeled) == 12
    owners = subs[subs.source_files.map(lambda s: any("/unlabeled/" in f for f in s))]
    assert set(zip(owners.building_id, owners.floor)) == {("ITB", 2)}
    assert set(subs["mode"]) == {"path", "point"}

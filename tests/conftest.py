"""Shared fixtures: real data location, small uploads built with fpkit.io.uploads, and the demo
campaign ingested and processed once per session (read-only; a test that writes copies it)."""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from fpkit.io.uploads import make_datapack

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("FPKIT_SHARED_DATA", ROOT.parent / "shared" / "data"))
REQUIRE_REAL = os.environ.get("FPKIT_REQUIRE_REAL_DATA") == "1"
DEMO = ROOT / "datasets" / "demo-campaign"


def real_data(*parts: str) -> Path:
    """Path into ../shared/data; skips the test when absent (fails when it is required)."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        msg = f"real data {p} not found (set FPKIT_SHARED_DATA)"
        if REQUIRE_REAL:
            pytest.fail(msg + " and FPKIT_REQUIRE_REAL_DATA=1")
        pytest.skip(msg)
    return p


def pack(i: int = 0, *, n_scans: int = 3, n_aps: int = 4, mode: str = "point",
         building: str | None = "B1", floor: int | None = 1, n_acc: int = 20, n_steps: int = 0,
         participant: str | None = None, **kw):
    """A small, deterministic upload; ``i`` makes its identity unique."""
    rng = np.random.default_rng(i)
    boot = 1_568_000_000_000 + i * 1000
    start = boot + 3_600_000 + i * 7
    rows = {k: [] for k in ("scan_num", "t_boot_us", "bssid", "ssid", "rss_dbm", "freq_mhz")}
    for s in range(n_scans):
        for a in range(n_aps):
            rows["scan_num"].append(s + 1)
            rows["t_boot_us"].append(3_600_000_000 + s * 4_000_000 + a * 1000)
            rows["bssid"].append(f"00:11:22:33:{s:02x}:{a:02x}")
            rows["ssid"].append(None if a == 0 else f"net{a}")
            rows["rss_dbm"].append(int(rng.integers(-95, -30)))
            rows["freq_mhz"].append(None if a == 1 else 2412 + 5 * a)
    t = 3_600_000_000 + np.arange(n_acc) * 52_000
    args = dict(participant=participant or f"user{i}", mode=mode,
                device_info="samsung,SM-G960F,26,samsung", boot_ms=boot, start_ms=start,
                end_ms=start + 20_000, start_latlon=(43.26 + i * 1e-5, -79.92),
                end_latlon=(43.2601, -79.9201) if mode == "path" else None, building=building,
                floor=floor, readings=rows if n_scans else None,
                sensors={"accelerometer": (t, rng.normal(0, 1, (n_acc, 3)) + [0, 0, 9.81])}
                if n_acc else None,
                light=(t[::5], rng.uniform(100, 400, len(t[::5]))) if n_acc else None,
                steps_boot_us=list(3_600_000_000 + np.arange(n_steps) * 550_000) or None,
                coarse_latlon=(43.2605, -79.9205))
    args.update(kw)
    return make_datapack(**args)


@pytest.fixture
def packs():
    return [pack(i) for i in range(5)]


@dataclass
class DemoDataset:
    src: Path        # datasets/demo-campaign
    ds: Path         # the ingested and processed dataset (do not write to it)
    ingest: object   # IngestReport
    processed: object  # ProcessResult

    @property
    def test(self) -> Path:
        return self.src / "test.parquet"


@pytest.fixture(scope="session")
def demo_dataset(tmp_path_factory) -> DemoDataset:
    """The bundled demo campaign, ingested (with participants and campaign.toml) and
    processed once for the whole session."""
    from fpkit.io import ingest
    from fpkit.processing import process
    ds = tmp_path_factory.mktemp("demo-dataset") / "ds"
    r = ingest([DEMO / "uploads"], ds, site=DEMO / "site.geojson",
               participants=DEMO / "participants.csv", config=DEMO / "campaign.toml",
               progress=False)
    return DemoDataset(DEMO, ds, r, process(ds, progress=False))


@pytest.fixture
def demo_copy(demo_dataset, tmp_path) -> Path:
    """A private copy of the processed demo dataset, for a test that writes to it."""
    return Path(shutil.copytree(demo_dataset.ds, tmp_path / "ds"))


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory):
    """``fpkit demo``'s result (every stage on the demo campaign), once for the session."""
    from fpkit.demo import run_demo
    return run_demo(tmp_path_factory.mktemp("demo-run") / "fpkit-demo")

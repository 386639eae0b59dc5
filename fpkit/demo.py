"""``fpkit demo``: every stage that exists, run on the bundled demo campaign: ingest, process,
localize (the demo's test set), score, report.

The demo campaign (``datasets/demo-campaign/``) is what ``fpkit simulate`` writes with the
default configuration (``tests/test_demo.py`` rebuilds it and fails if the committed files
differ): a thesis-sized campaign of about 400 uploads from 97 registered participants in three
buildings, with its ground truth and a localization test set.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from fpkit.errors import DemoError  # noqa: F401 (re-exported)
from fpkit.io import IngestReport, ingest
from fpkit.io.config import dataset_config
from fpkit.localize.run import LocalizeResult, localize
from fpkit.outputs import prepare_output_dir
from fpkit.processing import ProcessResult, format_summary, process
from fpkit.report import ReportResult, build_report
from fpkit.scores import DEFAULT_VARIANT, ScoreResult, leaderboard, reward_table, score_dataset

DEMO_DIR = "demo-campaign"


def find_demo_campaign() -> Path:
    """The bundled demo campaign: the source tree's ``datasets/demo-campaign/`` (a clone or an
    editable install), else the copy installed with the package (``fpkit/_demo_campaign/``,
    shipped in the wheel). Never the current folder: the demo is the same wherever it runs."""
    here = Path(__file__).resolve().parent
    for cand in (here.parent / "datasets" / DEMO_DIR, here / "_demo_campaign"):
        if (cand / "uploads").is_dir() and (cand / "test.parquet").is_file():
            return cand
    raise DemoError(f"the bundled demo campaign is missing: neither {here.parent / 'datasets'}"
                    f"/{DEMO_DIR} nor {here / '_demo_campaign'} holds it (reinstall fpkit)")


@dataclass
class DemoResult:
    out: Path
    ingest: IngestReport
    process: ProcessResult
    localize: LocalizeResult
    scores: ScoreResult
    report: ReportResult

    def summary(self) -> str:
        thr = self.report.summary.get("threshold", 30.0)
        lb = leaderboard(self.scores.scores, thr)
        board = "\n".join(f"  {i + 1:>2}. {r.participant_id:<12} {r.total_score:7.1f}"
                           for i, r in lb.head(5).iterrows())
        return (self.ingest.summary() + "\n\n" + format_summary(self.process) + "\n\n"
                + self.localize.summary() + "\n\n"
                + self.scores.headline(thr) + "\n" + board + "\n\n" + self.report.text()
                + "\n\n"
                f"demo finished; results in {self.out.resolve()}\n"
                f"  dataset: {(self.out / 'dataset').resolve()}\n"
                f"  rewards: {(self.out / 'dataset' / 'rewards.csv').resolve()}\n"
                f"  report:  {self.report.index.resolve()} (open it in a browser)")


def run_demo(out: Path, *, progress: bool | None = False) -> DemoResult:
    """Run every stage on the bundled demo campaign into ``out`` (an earlier demo output there
    is replaced; any other non-empty folder is refused); return what was produced."""
    src = find_demo_campaign()
    out = Path(out)
    # the demo always replaces its own earlier output (nothing in it is the user's)
    prepare_output_dir(out, command="demo", overwrite=True, error=DemoError)
    report = ingest([src / "uploads"], out / "dataset",
                    site=src / "site.geojson", participants=src / "participants.csv",
                    config=src / "campaign.toml", progress=progress)
    processed = process(out / "dataset", progress=progress)
    located = localize(src / "test.parquet", train=out / "dataset",
                       out=out / "predictions.parquet", save_model=out / "model.npz",
                       progress=progress)
    scored = score_dataset(out / "dataset", variant=DEFAULT_VARIANT, write=True,
                           progress=progress)
    score_dataset(out / "dataset", variant="valid", write=True, progress=progress)
    threshold = dataset_config(out / "dataset").scoring.reward_threshold
    reward_table(scored.scores, threshold).to_csv(out / "dataset" / "rewards.csv", index=False)
    rep = build_report(out / "dataset", out / "report", predictions=out / "predictions.parquet",
                       progress=progress)
    return DemoResult(out, report, processed, located, scored, rep)

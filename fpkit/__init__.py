"""fpkit: offline data analysis and localization for crowdsourced Wi-Fi fingerprints.

The stages, by name (each imported on first use, so ``import fpkit`` stays fast)::

    import fpkit
    fpkit.ingest(["uploads/"], "ds", site="site.geojson")     # campaign uploads -> dataset
    fpkit.process("ds")                                      # steps, labels, validity, fps
    train, buildings = fpkit.load_training("ds")
    model = fpkit.BlendLocalizer().fit(train, buildings)     # calibrated GP (6.4) + WKNN
    pred = model.predict(fpkit.read_test("test.parquet", buildings))
    fpkit.score("ds", write=True)                            # contribution scores (6.1.1)
    fpkit.build_report("ds", "reports/ds")                   # the campaign report
    fpkit.read_table("ds", "fingerprints")                   # any table as a DataFrame

Names (``help(fpkit.<name>)`` for each):

- ingest and datasets: ``ingest``, ``read_table``, ``open_table``, ``transaction``, ``read_site``,
  ``load_buildings``, ``describe`` (the tables' columns, units and dtypes),
  ``import_fingerprints``, ``ingest_ilc``, ``read_campaign_toml``, ``init_campaign`` (a
  commented ``campaign.toml``, what ``fpkit init`` writes);
- processing: ``process``, ``format_summary``, ``detect_steps``, ``check_validity``,
  ``fingerprint_matrix``;
- localization: ``BlendLocalizer`` (``fpkit localize``'s default), ``GPLocalizer``,
  ``WKNNLocalizer``, ``FloorClassifier``, ``load_training``,
  ``read_test``, ``error_table``, ``format_error_table``, ``localize_file`` (what
  ``fpkit localize`` runs);
- analytics and reports: ``score`` (= ``score_dataset``; awarded, over the campaign window),
  ``leaderboard``, ``reward_table``, ``participant_summary``, ``select_uploads``,
  ``score_group_table``, ``recruitment_table``, ``survey_locations``, ``table_6_2``,
  ``build_report``, ``plotting`` (every figure);
- survey planning: ``plan``, ``plan_budgets``, ``SurveyField``, ``plan_survey``,
  ``SurveyProblem``, ``PathUtility``, ``FloorGraph``, ``grid_graph``, ``walk_samples``,
  ``random_walk``, ``dataset_pilots``, ``pilot_kernel``, ``SurveyRequest`` (what
  ``plan_survey`` is asked), ``SurveyResult``;
- GP priors: ``Kernel`` (one kernel and its noise: scores, heatmaps, survey planning);
- simulation and the demo: ``simulate``, ``SimConfig``, ``run_demo``, ``demo_campaign`` (the
  bundled demo campaign's folder, in a checkout or an installed fpkit);
- engines (where per-floor work runs; docs/cli.md "Scaling"): ``open_engine``, ``LocalEngine``,
  ``DaskEngine``, and ``plan_floors`` (plan-survey for every floor);
- errors: ``FpkitError`` (the base of every error fpkit raises on bad input) and its children;
- subpackages: ``io``, ``importers``, ``processing``, ``localize``, ``gp``, ``scores``,
  ``analytics``, ``report``, ``survey``, ``sim``, ``geo``, ``buildings``, ``plotting``.

The command line (``fpkit --help``) runs the same functions.
"""

from __future__ import annotations

import logging

from fpkit._lazy import lazy_names
from fpkit.errors import (  # noqa: F401
    ConfigError,
    DatasetBusy,
    DatasetError,
    DemoError,
    EngineError,
    FingerprintFormatError,
    FpkitError,
    GraphError,
    IlcFormatError,
    IngestError,
    LocalizeError,
    NoDataError,
    NoTrainingDataError,
    PlanError,
    ReportError,
    SimError,
    SiteError,
    SurveyError,
)

__version__ = "0.1.0"

#: public name -> (module, attribute); attribute None means the module itself
_LAZY: dict[str, tuple[str, str | None]] = {
    # ingest and datasets
    "ingest": ("fpkit.io.ingestion", "ingest"),
    "IngestReport": ("fpkit.io.ingestion", "IngestReport"),
    "read_table": ("fpkit.io.dataset", "read_table"),
    "open_table": ("fpkit.io.dataset", "open_table"),
    "transaction": ("fpkit.io.dataset", "transaction"),
    "read_site": ("fpkit.io.site", "read_site"),
    "describe": ("fpkit.io.tables", "describe"),
    "import_fingerprints": ("fpkit.importers.fingerprint_sets", "import_fingerprints"),
    "ingest_ilc": ("fpkit.importers.ilc", "ingest_ilc"),
    "CampaignConfig": ("fpkit.io.config", "CampaignConfig"),
    "read_campaign_toml": ("fpkit.io.config", "read_campaign_toml"),
    "init_campaign": ("fpkit.io.campaign_init", "init_campaign"),
    "load_buildings": ("fpkit.buildings", "load_buildings"),
    # processing
    "process": ("fpkit.processing.pipeline", "process"),
    "ProcessResult": ("fpkit.processing.pipeline", "ProcessResult"),
    "detect_steps": ("fpkit.processing.steps", "detect_steps"),
    "check_validity": ("fpkit.processing.validity", "check_validity"),
    "fingerprint_matrix": ("fpkit.processing.fingerprints", "fingerprint_matrix"),
    "format_summary": ("fpkit.processing.pipeline", "format_summary"),
    # localization
    "GPLocalizer": ("fpkit.localize.gp_localizer", "GPLocalizer"),
    "BlendLocalizer": ("fpkit.localize.blend", "BlendLocalizer"),
    "WKNNLocalizer": ("fpkit.localize.wknn", "WKNNLocalizer"),
    "FloorClassifier": ("fpkit.localize.floors", "FloorClassifier"),
    "FingerprintSet": ("fpkit.localize.data", "FingerprintSet"),
    "load_training": ("fpkit.localize.data", "load_training"),
    "read_test": ("fpkit.localize.data", "read_test"),
    "localize_file": ("fpkit.localize.run", "localize"),
    "error_table": ("fpkit.localize.evaluate", "error_table"),
    "format_error_table": ("fpkit.localize.evaluate", "format_error_table"),
    # analytics and reports
    "score": ("fpkit.scores", "score_dataset"),
    "score_dataset": ("fpkit.scores", "score_dataset"),
    "score_submissions": ("fpkit.scores", "score_submissions"),
    "leaderboard": ("fpkit.scores", "leaderboard"),
    "reward_table": ("fpkit.scores", "reward_table"),
    "participant_summary": ("fpkit.analytics", "participant_summary"),
    "table_6_2": ("fpkit.analytics", "table_6_2"),
    "select_uploads": ("fpkit.analytics", "select_uploads"),
    "score_group_table": ("fpkit.analytics", "score_group_table"),
    "recruitment_table": ("fpkit.analytics", "recruitment_table"),
    "survey_locations": ("fpkit.scores", "survey_locations"),
    "build_report": ("fpkit.report.build", "build_report"),
    # survey planning
    "plan": ("fpkit.survey", "plan"),
    "plan_budgets": ("fpkit.survey.sweep", "plan_budgets"),
    "SurveyField": ("fpkit.survey.evaluate", "SurveyField"),
    "SurveyProblem": ("fpkit.survey.planners", "SurveyProblem"),
    "plan_survey": ("fpkit.survey.run", "plan_survey"),
    "PathUtility": ("fpkit.survey.utility", "PathUtility"),
    "FloorGraph": ("fpkit.survey.graph", "FloorGraph"),
    "grid_graph": ("fpkit.survey.graph", "grid_graph"),
    "walk_samples": ("fpkit.survey.utility", "walk_samples"),
    "random_walk": ("fpkit.survey.evaluate", "random_walk"),
    "dataset_pilots": ("fpkit.survey.run", "dataset_pilots"),
    "pilot_kernel": ("fpkit.survey.run", "pilot_kernel"),
    "Kernel": ("fpkit.gp", "Kernel"),
    "SurveyResult": ("fpkit.survey.run", "SurveyResult"),
    "SurveyRequest": ("fpkit.survey.request", "SurveyRequest"),
    # simulation and the demo
    "simulate": ("fpkit.sim.campaign", "simulate"),
    "SimConfig": ("fpkit.sim.campaign", "SimConfig"),
    "run_demo": ("fpkit.demo", "run_demo"),
    "demo_campaign": ("fpkit.demo", "find_demo_campaign"),
    # engines
    "open_engine": ("fpkit.engine", "open_engine"),
    "LocalEngine": ("fpkit.engine", "LocalEngine"),
    "DaskEngine": ("fpkit.engine", "DaskEngine"),
    "plan_floors": ("fpkit.survey.batch", "plan_floors"),
}
_SUBMODULES = ("io", "importers", "processing", "localize", "gp", "scores", "analytics",
               "report", "survey", "sim", "geo", "buildings", "plotting", "errors", "cli",
               "demo", "progress", "outputs", "schema", "engine")

__all__ = sorted(set(_LAZY) | {n for n in _SUBMODULES if n != "cli"} | {
    "__version__", "FpkitError", "NoDataError", "ConfigError", "DatasetBusy", "DatasetError",
    "DemoError", "EngineError", "FingerprintFormatError", "GraphError", "IlcFormatError",
    "IngestError", "LocalizeError", "NoTrainingDataError", "PlanError", "ReportError", "SimError",
    "SiteError", "SurveyError"})


__getattr__, __dir__ = lazy_names(__name__, globals(), _LAZY, _SUBMODULES, __all__)

logging.getLogger(__name__).addHandler(logging.NullHandler())

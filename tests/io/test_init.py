"""fpkit init: a commented campaign.toml that parses back to what was asked, a checked site
file, and notes on the checks these settings leave out (which process repeats)."""

from __future__ import annotations

import pytest

from fpkit.cli import main
from fpkit.io.campaign_init import KEY_DOCS, campaign_template, init_campaign
from fpkit.io.config import CampaignConfig, read_campaign_toml
from tests.conftest import DEMO


def test_the_template_documents_every_key_and_parses_to_the_defaults():
    text = campaign_template()
    from dataclasses import asdict
    keys = {(s, k) for s, v in asdict(CampaignConfig()).items() for k in v}
    assert keys == set(KEY_DOCS)
    for _, k in keys:
        assert f"{k} = " in text
    from fpkit.io.config import parse_campaign_toml
    assert parse_campaign_toml(text) == CampaignConfig()


def test_init_writes_the_values_given_and_checks_the_site(tmp_path, capsys):
    out = tmp_path / "campaign.toml"
    assert main(["init", str(out), "--site", str(DEMO / "site.geojson"), "--name", "Demo",
                 "--timezone", "America/Toronto", "--campus-ssid", "eduroam",
                 "--campus-ssid", "CampusSecure"]) == 0
    cfg = read_campaign_toml(out)
    assert cfg.campaign.name == "Demo" and cfg.campaign.timezone == "America/Toronto"
    assert cfg.campaign.campus_ssids == ("eduroam", "CampusSecure")
    assert cfg.scoring == CampaignConfig().scoring
    printed = capsys.readouterr().out
    assert "site: 3 buildings" in printed and "LIB" in printed and "note:" not in printed
    # an existing file is kept; an invalid value is refused before anything is written
    assert main(["init", str(out)]) == 2
    assert read_campaign_toml(out).campaign.name == "Demo"
    assert main(["init", str(tmp_path / "b.toml"), "--timezone", "Mars/Olympus"]) == 2
    assert not (tmp_path / "b.toml").exists()


def test_init_says_which_checks_cannot_run(tmp_path):
    r = init_campaign(tmp_path / "c.toml")
    assert any("campus_ssids is empty" in n for n in r.notes)
    with pytest.raises(Exception, match="pass overwrite=True"):
        init_campaign(tmp_path / "c.toml")


@pytest.mark.slow
def test_a_campaign_without_campus_ssids_is_said_so(tmp_path, demo_dataset, caplog):
    """Ingest and process each warn once; the report's Table 6.5 marks the fraud row."""
    import logging

    import pandas as pd

    from fpkit.io import ingest
    from fpkit.processing import format_summary, process
    from fpkit.report import build_report
    assert demo_dataset.processed.summary["not_run"] == []       # the demo lists its SSIDs
    assert demo_dataset.ingest.notes == []
    ds = tmp_path / "ds"
    with caplog.at_level(logging.WARNING, logger="fpkit"):
        rep = ingest([DEMO / "uploads" / "SCI"], ds, site=DEMO / "site.geojson",
                     progress=False)
    said = [r for r in caplog.records if "no campus_ssids" in r.getMessage()]
    assert len(said) == 1 and rep.notes and "note: the campaign configuration lists no " \
        "campus_ssids" in rep.summary()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="fpkit"):
        r = process(ds, progress=False)
    assert len([x for x in caplog.records if "no campus_ssids" in x.getMessage()]) == 1
    assert r.summary["not_run"] and "no campus_ssids" in r.summary["not_run"][0]
    assert "not run: the campaign configuration lists no campus_ssids" in format_summary(r)
    out = build_report(ds, tmp_path / "rep")
    t65 = pd.read_csv(out.tables["table_6_5"]).set_index("check")
    assert "not run (no campus_ssids)" in t65.at["location fraud", "note"]
    assert "network check not run (no campus_ssids)" in out.index.read_text()


def test_docs_campaign_md_documents_every_key_and_the_register():
    from pathlib import Path

    from fpkit.io.config import read_campaign_toml
    text = (Path(__file__).resolve().parents[2] / "docs" / "campaign.md").read_text()
    sections = {s: text.index(f"## `[{s}]`") for s, _ in KEY_DOCS}
    order = sorted(sections.values()) + [len(text)]
    for s, k in KEY_DOCS:
        start = sections[s]
        end = min(o for o in order if o > start)
        assert f"| `{k}` |" in text[start:end], f"[{s}] {k} is not documented"
    for col in ("participant_id", "registered_at", "recruitment", "department"):
        assert f"| `{col}` |" in text
    # the example is the real campaign's file, as the benchmarks use it
    real = read_campaign_toml(Path(__file__).resolve().parents[2] / "datasets" /
                              "mdcc-campaign.toml")
    for ssid in real.campaign.campus_ssids:
        assert f'"{ssid}"' in text

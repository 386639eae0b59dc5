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


def test_process_says_the_network_fraud_test_did_not_run(tmp_path, demo_dataset):
    from fpkit.io import ingest
    from fpkit.processing import format_summary, process
    assert demo_dataset.processed.summary["not_run"] == []       # the demo lists its SSIDs
    ds = tmp_path / "ds"
    ingest([DEMO / "uploads" / "SCI"], ds, site=DEMO / "site.geojson", progress=False)
    r = process(ds, progress=False)
    assert r.summary["not_run"] and "no campus_ssids" in r.summary["not_run"][0]
    assert "not run: location fraud by network" in format_summary(r)

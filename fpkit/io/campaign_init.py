"""A campaign's start (``fpkit init``): a commented ``campaign.toml`` with every key, its unit
and its default, and a check of the site file the campaign will be ingested with.

The written file parses back (:func:`fpkit.io.config.parse_campaign_toml`) to the defaults
with the values given here; optional keys whose default is "absent" (the analysis window) are
written commented out.
"""

from __future__ import annotations

import os
import textwrap
from dataclasses import asdict, dataclass, field
from pathlib import Path

from fpkit.errors import ConfigError, SiteError
from fpkit.io.config import CampaignConfig, CampaignInfo, _toml_value, parse_campaign_toml

#: (section, key) -> what it means, with its unit
KEY_DOCS: dict[tuple[str, str], str] = {
    ("campaign", "name"): "the campaign's name in reports",
    ("campaign", "timezone"): "IANA time zone; days, hours and the window count in it",
    ("campaign", "campus_ssids"): "the campus's Wi-Fi network names: an upload with readings "
                                  "but none of these is location fraud (empty: that test "
                                  "cannot run)",
    ("campaign", "start_date"): "first day of the analysis window, YYYY-MM-DD (inclusive)",
    ("campaign", "end_date"): "last day of the analysis window, YYYY-MM-DD (inclusive)",
    ("campaign", "test_participants"): "participant ids whose uploads are tests, left out",
    ("campaign", "test_buildings"): "building ids whose uploads are tests, left out",
    ("scoring", "grid_m"): "interval of the floor grid the scores are computed on, m "
                           "(Table 6.1)",
    ("scoring", "variance"): "kernel signal variance sf2, dBm^2 (Table 6.1)",
    ("scoring", "lengthscale_m"): "kernel length scale, m (Table 6.1)",
    ("scoring", "noise"): "noise variance sn2, dBm^2 (Table 6.1)",
    ("scoring", "beta_point"): "weight of a point upload's score (Table 6.1)",
    ("scoring", "beta_path"): "weight of a path upload's score (Table 6.1)",
    ("scoring", "reward_threshold"): "score a participant must reach to be rewarded",
    ("scoring", "path_locations"): "a path's survey locations: \"steps\" (its step events) or "
                                   "\"scans\" (its scan positions)",
    ("validity", "step_length_m"): "plausible step length of a path upload, m [low, high] "
                                   "(Sec. 6.4.1)",
    ("validity", "speed_m_s"): "plausible walking speed, m/s [low, high] (Sec. 6.4.1)",
    ("validity", "moving_point_steps"): "a point upload with this many steps or more moved "
                                        "(Sec. 6.4.1)",
    ("validity", "coarse_fix_max_km"): "a coarse position fix farther than this from the "
                                       "campus is location fraud, km",
    ("validity", "outside_tolerance_m"): "a label this close outside a perimeter counts as "
                                         "inside, m",
    ("validity", "max_offset_m"): "a path upload whose gyroscope-traced walk lies farther than "
                                  "this from its label is not_straight, m",
    ("validity", "reject_not_straight"): "not_straight uploads are invalid (false: flagged "
                                         "and kept valid, as the thesis kept them)",
    ("paths", "step_lengths"): "\"weinberg\": each step's length from its acceleration "
                               "amplitude, summing to the labelled length; \"equal\": the "
                               "thesis's equal steps",
    ("paths", "follow_heading"): "true: a not_straight walk's readings are placed along its "
                                 "gyroscope-traced walk instead of its label's line",
}


#: example values of the keys written commented out
EXAMPLES = {"start_date": "2019-09-01", "end_date": "2020-01-31"}


def campaign_template(cfg: CampaignConfig = CampaignConfig()) -> str:
    """``campaign.toml`` text of ``cfg`` with every key, a comment giving its meaning, unit
    and default, and the keys without a value commented out."""
    default = asdict(CampaignConfig())
    lines = ["# campaign.toml: fpkit's campaign configuration (every key is optional; the",
             "# defaults are the thesis's Table 6.1 and Sec. 6.4.1). fpkit ingest --config",
             "# copies it into a dataset; fpkit process, score and report read it there."]
    for section, values in asdict(cfg).items():
        lines.append(f"\n[{section}]")
        for key, value in values.items():
            doc = KEY_DOCS[(section, key)]
            d = default[section][key]
            shown = "absent" if d is None else _toml_value(d)
            lines += textwrap.wrap(f"{doc}; default {shown}", 92, initial_indent="# ",
                                   subsequent_indent="#   ")
            lines.append(f"{key} = {_toml_value(value)}" if value is not None
                         else f"# {key} = \"{EXAMPLES.get(key, '')}\"")
    return "\n".join(lines) + "\n"


@dataclass
class InitResult:
    """What :func:`init_campaign` wrote and found."""

    path: Path
    buildings: list[tuple[str, str, tuple[int, ...]]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        lines = [f"wrote {self.path}"]
        if self.buildings:
            lines.append(f"site: {len(self.buildings)} buildings")
            lines += [f"  {bid:<10} {name} (floors {', '.join(map(str, floors)) or 'none'})"
                      for bid, name, floors in self.buildings]
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)


def init_campaign(out: str | os.PathLike = "campaign.toml", *,
                  site: str | os.PathLike | None = None, name: str | None = None,
                  timezone: str | None = None, campus_ssids: tuple[str, ...] = (),
                  overwrite: bool = False) -> InitResult:
    """Write a commented ``campaign.toml`` (:func:`campaign_template`) and check ``site``.

    Parameters
    ----------
    out : path-like
        The file to write; an existing file is replaced only with ``overwrite``.
    site : path-like, optional
        The site file (``building_dict.json`` or GeoJSON) to check: read as ``fpkit ingest
        --site`` would, its buildings listed.
    name, timezone, campus_ssids
        Values of the ``[campaign]`` keys (default: fpkit's).

    Raises
    ------
    ConfigError
        ``out`` exists (without ``overwrite``) or is a folder, a value is invalid (an unknown
        time zone), or ``site`` cannot be read (the message names the file and building).
    """
    out = Path(out)
    if out.is_dir():
        raise ConfigError(f"{out} is a folder; give the campaign.toml file to write")
    if out.exists() and not overwrite:
        raise ConfigError(f"{out} exists; pass overwrite=True to replace it",
                          cli_message=f"{out} exists; pass --overwrite to replace it")
    info = CampaignInfo(**{**asdict(CampaignInfo()),
                           **({"name": name} if name is not None else {}),
                           **({"timezone": timezone} if timezone is not None else {}),
                           "campus_ssids": tuple(campus_ssids)})
    cfg = CampaignConfig(campaign=info)
    text = campaign_template(cfg)
    parse_campaign_toml(text, os.fspath(out))       # an invalid value is refused, not written
    result = InitResult(out)
    if site is not None:
        from fpkit.buildings import buildings_of
        from fpkit.io.site import read_site
        try:
            buildings = buildings_of(read_site(site))
        except SiteError as e:
            raise ConfigError(str(e)) from None
        result.buildings = [(b.building_id, b.name, tuple(b.floors))
                            for b in buildings.values()]
        no_floors = [b.building_id for b in buildings.values() if not b.floors]
        if no_floors:
            result.notes.append(f"{len(no_floors)} buildings name no floors: "
                                + ", ".join(no_floors))
    if not cfg.campaign.campus_ssids:
        result.notes.append("campus_ssids is empty: the location-fraud test by network cannot "
                            "run until you list the campus's Wi-Fi names")
    if cfg.campaign.timezone == "UTC":
        result.notes.append("timezone is UTC: set the campus's zone so days and hours are "
                            "local")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, out)
    return result

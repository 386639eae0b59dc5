"""Campaign configuration (``campaign.toml``) and the participant register (``participants.csv``).

``campaign.toml``, every key optional (defaults: the thesis's Table 6.1 and Sec. 6.4.1)::

    [campaign]
    name = "McMaster 2019"
    timezone = "America/Toronto"        # IANA name; analyses count days in it
    campus_ssids = ["eduroam", "MacSecure"]
    start_date = "2019-09-01"           # optional analysis window (inclusive dates)
    end_date = "2020-01-31"
    test_participants = ["test"]        # uploads of these participants are test uploads
    test_buildings = ["0"]              # uploads naming these buildings are test uploads

    [scoring]                           # Table 6.1
    grid_m = 2.0                        # grid interval, m
    variance = 50.0                     # kernel signal variance sf2, dBm^2
    lengthscale_m = 20.0                # kernel length scale l, m
    noise = 10.0                        # noise variance sn2, dBm^2
    beta_point = 1.0
    beta_path = 3.0
    reward_threshold = 30.0
    path_locations = "steps"            # a path's S: "steps" (step events) or "scans"

    [validity]                          # Sec. 6.4.1
    step_length_m = [0.3, 0.8]
    speed_m_s = [0.5, 1.6]
    moving_point_steps = 3              # this many steps or more during a point collection
    coarse_fix_max_km = 5.0             # a coarse fix farther than this from campus: fraud
    outside_tolerance_m = 1.0           # a label this close outside a perimeter counts as in
    max_offset_m = 3.0                  # a walk this far off its label is not_straight, m
    reject_not_straight = true          # false: not_straight uploads stay valid (flagged)

    [paths]                             # placing a path's readings (docs/science.md sec. 4)
    step_lengths = "weinberg"           # "weinberg" (from each step's acceleration) or "equal"
    follow_heading = false              # true: not_straight walks placed along their heading
"""

from __future__ import annotations

import csv
import datetime as dt
import math
import os
import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

from fpkit.errors import ConfigError  # noqa: F401 (re-exported)

if TYPE_CHECKING:
    from fpkit.gp import Kernel

#: Said once by ingest and by process when the campaign configuration names no campus network.
NO_CAMPUS_SSIDS = ("the campaign configuration lists no campus_ssids, so location fraud by "
                   "network is not checked (only the coarse-fix distance is); give "
                   "campaign.toml's [campaign] campus_ssids (fpkit init writes the key; "
                   "docs/campaign.md)")


@dataclass(frozen=True)
class CampaignInfo:
    name: str = "campaign"
    timezone: str = "UTC"
    campus_ssids: tuple[str, ...] = ()
    start_date: str | None = None
    end_date: str | None = None
    test_participants: tuple[str, ...] = ()
    test_buildings: tuple[str, ...] = ()


@dataclass(frozen=True)
class ScoringParams:
    """Table 6.1 of the thesis."""

    grid_m: float = 2.0
    variance: float = 50.0
    lengthscale_m: float = 20.0
    noise: float = 10.0
    beta_point: float = 1.0
    beta_path: float = 3.0
    reward_threshold: float = 30.0
    path_locations: str = "steps"

    @property
    def kernel(self) -> "Kernel":
        """The exponential kernel of ``variance``, ``lengthscale_m`` and ``noise``."""
        from fpkit.gp import Kernel
        return Kernel(self.variance, self.lengthscale_m, self.noise)


@dataclass(frozen=True)
class ValidityParams:
    """Thresholds of the validity filters (Sec. 6.4.1)."""

    step_length_m: tuple[float, float] = (0.3, 0.8)
    speed_m_s: tuple[float, float] = (0.5, 1.6)
    moving_point_steps: int = 3
    coarse_fix_max_km: float = 5.0
    outside_tolerance_m: float = 1.0
    max_offset_m: float = 3.0
    reject_not_straight: bool = True


@dataclass(frozen=True)
class PathParams:
    """How path uploads' readings are placed along their walks (docs/science.md sec. 4)."""

    step_lengths: str = "weinberg"
    follow_heading: bool = False


@dataclass(frozen=True)
class CampaignConfig:
    campaign: CampaignInfo = field(default_factory=CampaignInfo)
    scoring: ScoringParams = field(default_factory=ScoringParams)
    validity: ValidityParams = field(default_factory=ValidityParams)
    paths: PathParams = field(default_factory=PathParams)

    @property
    def tz(self) -> ZoneInfo:
        return ZoneInfo(self.campaign.timezone)


def dataclass_from_table(cls, table: dict, where: str):
    """An instance of dataclass ``cls`` from a TOML table, each value checked against the kind
    of its default (unknown keys, wrong kinds and non-finite numbers are errors).

    Raises
    ------
    ConfigError
        The message names ``where`` and the key.
    """
    known = {f.name: f for f in fields(cls)}
    kwargs = {}
    for k, v in table.items():
        if k not in known:
            raise ConfigError(f"{where}: unknown key {k!r} (known: {', '.join(known)})")
        default = getattr(cls(), k)
        try:
            if isinstance(default, tuple):
                if not isinstance(v, list):
                    raise TypeError
                v = tuple(type(default[0])(x) for x in v) if default else tuple(str(x) for x in v)
                if default and len(v) != len(default):
                    raise TypeError
            elif isinstance(default, bool):
                if not isinstance(v, bool):
                    raise TypeError
            elif default is None:
                v = None if v is None else str(v)
            elif isinstance(default, (int, float)):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or (
                        isinstance(default, int) and not isinstance(v, int)):
                    raise TypeError
                v = type(default)(v)
                if not math.isfinite(v):
                    raise TypeError
            else:
                v = str(v)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: {k} = {v!r} is not of the expected kind "
                              f"(like {default!r})") from None
        kwargs[k] = v
    return cls(**kwargs)


def parse_campaign_toml(text: str, src: str = "campaign.toml") -> CampaignConfig:
    """Parse and validate ``campaign.toml`` text (unknown sections or keys are errors)."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{src}: not valid TOML ({e})") from None
    sections = {"campaign": CampaignInfo, "scoring": ScoringParams, "validity": ValidityParams,
                "paths": PathParams}
    parts = {}
    for k, v in d.items():
        if k not in sections or not isinstance(v, dict):
            raise ConfigError(f"{src}: unknown section [{k}] (known: {', '.join(sections)})")
        parts[k] = dataclass_from_table(sections[k], v, f"{src} [{k}]")
    cfg = CampaignConfig(**parts)
    try:
        ZoneInfo(cfg.campaign.timezone)
    except (ZoneInfoNotFoundError, ValueError):
        raise ConfigError(f"{src} [campaign]: unknown time zone "
                          f"{cfg.campaign.timezone!r}") from None
    if cfg.paths.step_lengths not in ("weinberg", "equal"):
        raise ConfigError(f"{src} [paths]: step_lengths = {cfg.paths.step_lengths!r} "
                          "is not \"weinberg\" or \"equal\"")
    if cfg.scoring.path_locations not in ("steps", "scans"):
        raise ConfigError(f"{src} [scoring]: path_locations = {cfg.scoring.path_locations!r} "
                          "is not \"steps\" or \"scans\"")
    for key in ("start_date", "end_date"):
        val = getattr(cfg.campaign, key)
        if val is not None:
            try:
                dt.date.fromisoformat(val)
            except ValueError:
                raise ConfigError(f"{src} [campaign]: {key} = {val!r} is not a YYYY-MM-DD "
                                  "date") from None
    return cfg


def read_campaign_toml(path: str | os.PathLike) -> CampaignConfig:
    try:
        with open(path, "rb") as fh:
            text = fh.read().decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{os.fspath(path)}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{os.fspath(path)}: a folder, not a campaign.toml file") from None
    return parse_campaign_toml(text, os.fspath(path))


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v)


def dump_campaign_toml(cfg: CampaignConfig, header: str = "") -> str:
    """TOML text of ``cfg`` (``None`` values are left out); parses back to an equal config."""
    lines = [f"# {ln}" for ln in header.splitlines()]
    for section, values in asdict(cfg).items():
        lines.append(f"\n[{section}]")
        for k, v in values.items():
            if v is not None:
                lines.append(f"{k} = {_toml_value(v)}")
    return "\n".join(lines).lstrip("\n") + "\n"


RECRUITMENT = ("teaching", "poster")
PARTICIPANT_COLUMNS = ("participant_id", "registered_at", "recruitment", "department")


def read_participants(path: str | os.PathLike, tz: ZoneInfo | None = None) -> list[dict]:
    """Read ``participants.csv`` into rows of the ``participants`` table.

    Columns: ``participant_id`` (required, unique), ``registered_at`` (ISO-8601; without an
    offset it is read in ``tz``, the campaign's time zone), ``recruitment`` (``teaching`` or
    ``poster``, may be empty), ``department`` (free text, may be empty). Extra columns are
    ignored.

    Raises
    ------
    ConfigError
        Missing column, empty or repeated id, bad time or recruitment value; the message names
        the file and line.
    """
    src = os.fspath(path)
    tz = tz or ZoneInfo("UTC")
    rows, seen = [], set()
    try:
        fh = open(src, newline="", encoding="utf-8-sig")
    except FileNotFoundError:
        raise ConfigError(f"{src}: file not found") from None
    with fh:
        reader = csv.DictReader(fh)
        missing = [c for c in ("participant_id",) if c not in (reader.fieldnames or [])]
        if missing:
            raise ConfigError(f"{src}: no column {missing[0]!r} (columns: "
                              f"{', '.join(reader.fieldnames or [])})")
        for line, r in enumerate(reader, start=2):
            pid = (r.get("participant_id") or "").strip()
            if not pid:
                raise ConfigError(f"{src}:{line}: empty participant_id")
            if pid in seen:
                raise ConfigError(f"{src}:{line}: participant {pid!r} listed twice")
            seen.add(pid)
            reg = (r.get("registered_at") or "").strip()
            reg_ms = None
            if reg:
                try:
                    t = dt.datetime.fromisoformat(reg)
                except ValueError:
                    raise ConfigError(f"{src}:{line}: registered_at {reg!r} is not an ISO-8601 "
                                      "time") from None
                if t.tzinfo is None:
                    t = t.replace(tzinfo=tz)
                reg_ms = int(round(t.timestamp() * 1000))
            rec = (r.get("recruitment") or "").strip().lower() or None
            if rec is not None and rec not in RECRUITMENT:
                raise ConfigError(f"{src}:{line}: recruitment {rec!r} is not one of "
                                  f"{', '.join(RECRUITMENT)}")
            dep = (r.get("department") or "").strip() or None
            rows.append({"participant_id": pid, "registered_at_ms": reg_ms,
                         "recruitment": rec, "department": dep})
    return rows


def dataset_config(dataset: str | os.PathLike,
                   config: CampaignConfig | str | os.PathLike | None = None) -> CampaignConfig:
    """The campaign configuration a stage uses on ``dataset``: ``config`` when given (a
    :class:`CampaignConfig`, or the path of a ``campaign.toml``, as ``fpkit ingest`` takes
    it), else the dataset's own ``campaign.toml`` (copied there by ``fpkit ingest
    --config``), else the thesis's defaults (:class:`CampaignConfig`)."""
    if isinstance(config, (str, os.PathLike)):
        return read_campaign_toml(config)
    if config is not None:
        if not isinstance(config, CampaignConfig):
            raise ConfigError(f"config must be a CampaignConfig or the path of a "
                              f"campaign.toml, not {type(config).__name__}")
        return config
    toml = Path(dataset) / "campaign.toml"
    return read_campaign_toml(toml) if toml.exists() else CampaignConfig()

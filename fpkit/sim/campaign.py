"""The campaign simulator: participants, their collections, the uploads and the truth.

:func:`simulate` writes a campaign directory::

    uploads/<building>/<floor>/[erroneous/]<participant>_<mode>_<yyyymmddHHMMSS>.pbf[.err]
    site.geojson  participants.csv  campaign.toml  test.parquet
    truth/  submissions, readings, steps, phones, aps, errors (parquet), floor_graphs.json

Positions in ``truth/`` and ``test.parquet`` are ``x_m``, ``y_m`` in each building's frame: east
and north metres from the first vertex of its perimeter in ``site.geojson`` (the south-west
corner), with ``lat_deg``, ``lon_deg`` beside them.

Behaviour follows the thesis (Sec. 6.2-6.4): 97 registrations over the term (17 taught in person,
80 from posters, of whom 37 ever upload); participants of the Low, Borderline and High score
groups of Table 6.3 in proportions by recruitment group; path share 0.71 for taught participants
and 0.27 for the others (Table 6.4); Borderline participants stop once their score, computed
with the campaign's own scoring (6.1.1) in upload order, reaches the reward threshold of 30; most
give up within the first hour. Error rates follow Table 6.5.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import time
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from fpkit.buildings import Building
from fpkit.errors import SimError  # noqa: F401 (re-exported)
from fpkit.gp import TABLE_6_1, FloorPosterior, Kernel
from fpkit.io.config import ConfigError, dataclass_from_table
from fpkit.io.decode import check_message, submission_id
from fpkit.io.sources import parse_header
from fpkit.io.uploads import make_datapack, upload_path, write_upload
from fpkit.outputs import prepare_output_dir
from fpkit.scores import floor_grid
from fpkit.sim import motion, phones, radio, site

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SimConfig:
    """Simulation settings; every field can be set in ``sim.toml`` (a flat table)."""

    seed: int = 20190901
    n_buildings: int = 3
    floors_min: int = 2
    floors_max: int = 4
    start_date: str = "2019-09-03"
    end_date: str = "2020-01-31"
    timezone: str = "America/Toronto"
    n_teaching: int = 17
    n_poster: int = 80
    poster_uploading: int = 37
    reward_threshold: float = 30.0
    # error rates (Table 6.5: 16 outside of 415, 39 abnormal walks of 187 paths, 38 moving
    # points of 228); the odd off-campus upload; copies and broken files as the real server had
    outside_rate: float = 0.038
    abnormal_walk_rate: float = 0.2
    moving_point_rate: float = 0.15
    fraud_rate: float = 0.005
    duplicate_rate: float = 0.016
    corrupt_rate: float = 0.006
    # the server's own checks set aside most uploads with an error and a few without
    server_flags_error: float = 0.8
    server_flags_valid: float = 0.03
    stale_scan_rate: float = 0.055
    spread_scan_rate: float = 0.1
    coarse_fix_rate: float = 0.78
    label_error_m: float = 1.0
    test_spots_per_floor: int = 12
    test_floors_per_building: int = 2
    # a city (a chain of sites): n_sites independent campuses, each of n_buildings buildings
    # and its own participants (n_teaching, n_poster per site), 1.5 km apart; building ids
    # "S001-ENG", ... Sites are simulated in parallel on an engine (fpkit.engine).
    n_sites: int = 1

    @classmethod
    def from_toml(cls, path: str | Path) -> "SimConfig":
        """Read ``sim.toml``: a flat table of any of these fields."""
        try:
            d = tomllib.loads(Path(path).read_text())
            return dataclass_from_table(cls, d, str(path))
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise SimError(f"{path}: cannot read ({e})") from None
        except ConfigError as e:
            raise SimError(str(e)) from None


@dataclass
class Participant:
    pid: str
    recruitment: str
    department: str
    registered_s: float
    kind: str            # "none", "low", "borderline", "high"
    p_path: float
    phone: phones.Phone
    boot_s: float
    score: float = 0.0
    stopped: bool = False


@dataclass
class Slot:
    """A planned collection: who, when (Unix s), where, how."""

    t_s: float
    who: Participant
    building: site.Building
    floor: int
    mode: str
    order: int = 0


@dataclass
class Truth:
    submissions: list = field(default_factory=list)
    readings: list = field(default_factory=list)
    steps: list = field(default_factory=list)
    errors: list = field(default_factory=list)


DEPARTMENTS = ["Engineering", "Science", "Health Sciences", "Business", "Humanities",
               "Social Sciences"]


def _registrations(rng, cfg: SimConfig, tz) -> np.ndarray:
    """Registration times (Unix s): most in October-November, few in December (exams), a
    trickle in January (Fig. 6.5)."""
    start = dt.datetime.fromisoformat(cfg.start_date).replace(tzinfo=tz).timestamp()
    end = dt.datetime.fromisoformat(cfg.end_date).replace(tzinfo=tz).timestamp()
    n = cfg.n_teaching + cfg.n_poster
    months = np.array([0.12, 0.36, 0.34, 0.06, 0.12])
    span = (end - start) / len(months)
    m = rng.choice(len(months), size=n, p=months / months.sum())
    day = start + m * span + rng.uniform(0, span, n)
    # office hours, 9-18 h local
    day = day - (day - start) % 86400 + rng.uniform(9, 18, n) * 3600
    return np.sort(day)


def _participants(rng, cfg: SimConfig, tz) -> list[Participant]:
    reg = _registrations(rng, cfg, tz)
    order = rng.permutation(len(reg))
    people = []
    poster_up = set(rng.choice(cfg.n_poster, cfg.poster_uploading, replace=False).tolist())
    for i, k in enumerate(order):
        teaching = i < cfg.n_teaching
        if teaching:
            kind = str(rng.choice(["low", "borderline", "high"], p=[0.1, 0.7, 0.2]))
            p_path = 0.71
        elif (i - cfg.n_teaching) in poster_up:
            kind = str(rng.choice(["low", "borderline", "high"], p=[0.75, 0.15, 0.1]))
            p_path = 0.27
        else:
            kind, p_path = "none", 0.0
        if kind == "low":
            p_path = min(p_path, 0.19)
        letters = "".join(rng.choice(list("abcdefghijklmnopqrstuvwxyz"), 5))
        pid = f"{letters}{int(rng.integers(1, 999))}"
        phone = phones.draw_phone(rng, pid)
        people.append(Participant(pid, "teaching" if teaching else "poster",
                                  str(rng.choice(DEPARTMENTS, p=[.4, .3, .1, .1, .05, .05])),
                                  float(reg[k]), kind, p_path, phone,
                                  float(reg[k] - rng.uniform(2, 200) * 3600)))
    return people


def _plan(rng, cfg: SimConfig, people: list[Participant], buildings) -> list[Slot]:
    """Sessions and collection slots per participant (Tables 6.3-6.4)."""
    slots = []
    for p in people:
        if p.kind == "none":
            continue
        n_sessions = {"low": int(rng.choice([1, 1, 1, 1, 2])), "borderline":
                      int(rng.integers(1, 4)), "high": int(rng.integers(3, 7))}[p.kind]
        n_total = {"low": 1 + int(rng.poisson(1.8)), "borderline": 40,
                   "high": int(rng.integers(18, 34))}[p.kind]
        # first session right after registration for ~90% (T_r2fs < 1 h)
        t = p.registered_s + (rng.uniform(120, 1800) if rng.uniform() < 0.9 else
                              rng.uniform(1, 20) * 86400)
        per = np.full(n_sessions, n_total // n_sessions)
        per[: n_total % n_sessions] += 1
        home = buildings[int(rng.integers(len(buildings)))]
        for s in range(n_sessions):
            b = home if (s == 0 or rng.uniform() < 0.4) else buildings[
                int(rng.integers(len(buildings)))]
            floor = int(rng.choice(b.floors))
            tt = t
            for _ in range(int(per[s])):
                if p.kind == "high" and rng.uniform() < 0.15:
                    floor = int(rng.choice(b.floors))
                mode = "path" if rng.uniform() < p.p_path else "point"
                slots.append(Slot(tt, p, b, floor, mode))
                tt += rng.uniform(40, 240)
            # next session: later that day or days to weeks later
            t = tt + (rng.uniform(1, 4) * 3600 if rng.uniform() < 0.3 else
                      rng.uniform(1, 21) * 86400)
    slots.sort(key=lambda s: s.t_s)
    for i, s in enumerate(slots):
        s.order = i
    return slots


def _inside_point(rng, b: site.Building) -> np.ndarray:
    """A point where someone might stand: a corridor or a room, not in a wall."""
    if rng.uniform() < 0.5:
        return np.array([rng.uniform(2, b.width_m - 2),
                         b.corridor_y + rng.uniform(-0.8, 0.8)])
    return np.array([rng.uniform(1.5, b.width_m - 1.5), rng.choice(
        [rng.uniform(1.5, b.corridor_y - 2.0), rng.uniform(b.corridor_y + 2.0,
                                                            b.depth_m - 1.5)])])


def _outside(rng, b: site.Building) -> np.ndarray:
    """A label 3-20 m outside the perimeter."""
    d = rng.uniform(3, 20)
    side = int(rng.integers(4))
    x, y = rng.uniform(0, b.width_m), rng.uniform(0, b.depth_m)
    return np.array([[x, -d], [x, b.depth_m + d], [-d, y], [b.width_m + d, y]][side])


class _Scorer:
    """Contribution scores (6.1.1) as the campaign's server computed them, per floor, in upload
    order: the library's scorer (:class:`fpkit.gp.FloorPosterior` on the floor's scoring grid,
    :func:`fpkit.scores.floor_grid`), so a simulated participant reaches the reward threshold
    exactly when ``fpkit score`` would say so for the same locations."""

    def __init__(self, grid_m: float = 2.0, kernel: Kernel = TABLE_6_1):
        self.grid_m = grid_m
        self.kernel = kernel
        self.floors: dict[tuple, FloorPosterior] = {}

    def _posterior(self, b: site.Building, floor: int) -> FloorPosterior:
        key = (b.building_id, floor)
        if key not in self.floors:
            outline = Building(b.building_id, b.name, tuple(b.floors), b.frame,
                               np.array([[0.0, 0.0], [b.width_m, 0.0], [b.width_m, b.depth_m],
                                         [0.0, b.depth_m]]))
            self.floors[key] = FloorPosterior(floor_grid(outline, self.grid_m), self.kernel)
        return self.floors[key]

    def score(self, b: site.Building, floor: int, xy: np.ndarray, beta: float) -> float:
        return beta * self._posterior(b, floor).add(np.atleast_2d(np.asarray(xy, float)))


def _scan_readings(rng, cfg, aps, b, rp, phone, xy_at, floor, scan_t, t_boot0_s):
    """Readings for scans at times ``scan_t`` (s since start): (rows, truth rows).

    Each scan reports every BSSID the phone hears above its threshold; its readings share the
    scan's timestamp, except in a fraction ``spread_scan_rate`` of scans whose readings arrive
    over up to 0.5 s (as measured on the real uploads).
    """
    if not len(scan_t):
        return [], []
    xy = np.array([xy_at(t) for t in scan_t])
    mean = radio.true_rss(aps, b, rp, xy, np.full(len(xy), floor))
    obs = mean + rng.normal(0, rp.noise_db, mean.shape)
    rep = np.round(phone.gain * obs + phone.offset_db)
    scan_i, ap_i = np.nonzero(rep > phone.threshold_dbm)
    # readings in a random order within each scan, as phones list them
    order = np.lexsort((rng.uniform(size=len(scan_i)), scan_i))
    scan_i, ap_i = scan_i[order], ap_i[order]
    spread_scan = rng.uniform(size=len(scan_t)) < cfg.spread_scan_rate
    jitter = np.where(spread_scan[scan_i], rng.uniform(0, 0.5, len(scan_i)), 0.0)
    t_us = np.round((t_boot0_s + np.asarray(scan_t)[scan_i] + jitter) * 1e6).astype(np.int64)
    rows = list(zip((scan_i + 1).tolist(), t_us.tolist(), aps.bssid[ap_i].tolist(),
                    [s or None for s in aps.ssid[ap_i].tolist()],
                    rep[scan_i, ap_i].astype(int).tolist(), aps.freq[ap_i].astype(int).tolist()))
    truth = list(zip((scan_i + 1).tolist(), aps.bssid[ap_i].tolist(), t_us.tolist(),
                     xy[scan_i, 0].tolist(), xy[scan_i, 1].tolist(),
                     mean[scan_i, ap_i].tolist()))
    return rows, truth


@dataclass
class _Collection:
    """One simulated collection before its scans: where the phone was and when it stepped."""

    xy0: np.ndarray | None        # a point's spot (m), None for a path
    walk: object                  # a path's motion.Walk, None for a point
    duration: float               # s
    step_t: np.ndarray            # true step times, s since the start
    step_xy: np.ndarray           # true step positions (n, 2), m
    xy_at: object                 # s since the start -> true position (2,), m
    errors: list                  # (kind, detail) injected so far


def _collection(rng, cfg: SimConfig, b: site.Building, mode: str) -> _Collection:
    """Where and how one collection happens: a point's spot (and, for a moving point, its few
    steps) or a path's walk along the corridors (and its abnormal walking), with the injected
    errors so far."""
    errs = []
    u = rng.uniform
    if mode == "point":
        xy0 = _inside_point(rng, b)
        duration = float(np.clip(rng.lognormal(np.log(11), 1.5), 1.5, 600))
        moving = u() < cfg.moving_point_rate
        walk = None
        if moving:
            errs.append(("moving_point", "walked a few steps while collecting"))
            n_st = int(rng.integers(3, 9))
            st_t = np.sort(rng.uniform(0.5, max(duration - 0.5, 1.0), n_st))
            st_xy = xy0 + np.cumsum(rng.normal(0, 0.4, (n_st, 2)), 0)
        else:
            st_t, st_xy = np.zeros(0), np.zeros((0, 2))
        xy_at = lambda s, xy0=xy0: xy0 + rng.normal(0, 0.05, 2)  # noqa: E731
    else:
        length = float(np.clip(rng.lognormal(np.log(36), 0.45), 8, 100))
        route = motion.corridor_route(rng, b.graph_nodes, b.graph_edges, length,
                                      turn=u() < 0.15)
        abnormal = u() < cfg.abnormal_walk_rate
        speed, step = float(u(0.9, 1.4)), float(u(0.55, 0.75))
        if abnormal and u() < 0.4:
            speed = float(u(0.25, 0.45))
            errs.append(("abnormal_walking", f"dawdled at {speed:.2f} m/s"))
        walk = motion.walk_steps(rng, route, speed, step, pause=u() < 0.2)
        duration = walk.duration_s
        st_t, st_xy = walk.step_t, walk.step_xy
        cum_t, cum_s = walk.progress_knots()
        xy_at = lambda s, w=walk, ct=cum_t, cs=cum_s: motion.along(  # noqa: E731
            w.polyline, np.array([np.interp(s, ct, cs)]))[0]
        if abnormal and not errs:
            errs.append(("abnormal_walking", "end label far from where the walk ended"))
    return _Collection(xy0 if mode == "point" else None, walk, duration, st_t, st_xy, xy_at,
                       errs)


def _simulate_upload(rng, cfg: SimConfig, slot: Slot, ap, rp, scorer: _Scorer, truth: Truth,
                     history: dict[str, list[float]], tree: Path, tz) -> None:
    """One upload of the campaign: the collection, its scans and readings, labels, sensors and
    step events; scored as the server scored it; written into the campaign tree (corrupted or
    copied now and then), with its truth."""
    p = slot.who
    b, floor, mode = slot.building, slot.floor, slot.mode
    col = _collection(rng, cfg, b, mode)
    xy0, walk, duration, st_t, st_xy, xy_at, errs = (col.xy0, col.walk, col.duration,
                                                     col.step_t, col.step_xy, col.xy_at,
                                                     col.errors)
    u = rng.uniform
    start_ms = int(round(slot.t_s * 1000))
    end_ms = start_ms + int(round(duration * 1000))
    # the phone: boot time (reboots now and then), scans with the throttle
    if slot.t_s - p.boot_s > 86400 * u(1, 6):
        p.boot_s = slot.t_s - u(600, 36000)
    boot_ms = int(round(p.boot_s * 1000))

    def t_us(s, base=slot.t_s - p.boot_s):
        """Seconds since the collection start -> the phone's clock (us since boot)."""
        return np.round((base + np.asarray(s, float)) * 1e6).astype(np.int64)
    hist = history.setdefault(p.pid, [])
    k_max = int(rng.choice([1, 2, 3, 3, 3, 3, 4, 5, 6])) if mode == "point" else None
    scans = [t - slot.t_s for t in phones.scan_times(rng, p.phone, slot.t_s,
                                                     slot.t_s + duration, hist, mode,
                                                     k_max)]
    if u() < cfg.stale_scan_rate:
        scans = [-float(u(1, 20))] + scans
    fraud = u() < cfg.fraud_rate
    if fraud:
        errs.append(("location_fraud", "uploaded from off campus"))
        rows = [(k + 1, int(t_us(s)), f"f8:1a:67:{k % 256:02x}:9b:{j:02x}", f"HOME-{j}",
                 int(rng.integers(-80, -40)), 2437) for k, s in enumerate(scans)
                for j in range(3)]
        rtruth = []
    else:
        rows, rtruth = _scan_readings(rng, cfg, ap, b, rp, p.phone,
                                      lambda s, f=xy_at: f(max(s, 0.0)), floor, scans,
                                      slot.t_s - p.boot_s)
    # labels
    lab0 = (xy0 if mode == "point" else walk.polyline[0]) + rng.normal(0, cfg.label_error_m, 2)
    lab1 = None if mode == "point" else walk.polyline[-1] + rng.normal(0, cfg.label_error_m, 2)
    if mode == "path" and errs and errs[0][1].startswith("end label"):
        direction = (walk.polyline[-1] - walk.polyline[0])
        direction = direction / (np.linalg.norm(direction) + 1e-9)
        lab1 = walk.polyline[0] + direction * float(np.linalg.norm(
            walk.polyline[-1] - walk.polyline[0])) * float(u(0.25, 0.45) if u() < 0.5
                                                           else u(1.8, 2.6))
    if u() < cfg.outside_rate:
        errs.append(("outside_building", "label marked outside the building"))
        lab0 = _outside(rng, b)
    # labels as a map click gives them, to 1e-7 degrees (about 1 cm): the frame's trigonometry
    # differs in the last bit between CPUs (numpy's AVX-512 and AVX2 paths), the files must not
    def to_ll(v, fr=b.frame):
        return tuple(round(float(c), 7) for c in fr.to_latlon(v[0], v[1]))
    coarse = None
    if fraud:
        coarse = to_ll(np.array([u(5000, 40000), u(5000, 40000)]))
    elif u() < cfg.coarse_fix_rate:
        coarse = to_ll(np.array([b.width_m / 2, b.depth_m / 2]) + rng.normal(0, 25, 2))
    sensors, light = None, None
    t5 = np.arange(0, duration, 0.2) + u(0, 0.2)
    mag = (t5, np.array([17.3, 17.9, -40.3]) + rng.normal(0, 1.5, (len(t5), 3)))
    light = (t_us(t5), np.clip(rng.normal(214, 40) + rng.normal(0, 5, len(t5)),
                                            0, None))
    if mode == "path":
        ta, acc = motion.accelerometer(rng, st_t, duration, p.phone.accel_hz, True)
        # linear acceleration (gravity removed) at 5 Hz: no stage uses it, and it is the
        # heaviest stream after the accelerometer
        sub = slice(None, None, max(int(round(p.phone.accel_hz / 5)), 1))
        tl, lin = ta[sub], (acc - acc.mean(0))[sub]
        gyro_t = t5
        sensors = {"accelerometer": (t_us(ta), acc),
                   "linear_acceleration": (t_us(tl), lin),
                   "gyroscope": (t_us(gyro_t), motion.gyroscope(rng, walk, gyro_t, ta, acc)),
                   "magnetometer": (t_us(mag[0]), mag[1])}
    else:
        sensors = {"magnetometer": (t_us(mag[0]), mag[1])}
    phone_steps = (motion.phone_step_events(rng, st_t, p.phone.step_miss) if len(st_t)
                   else np.zeros(0))
    cols = dict(zip(("scan_num", "t_boot_us", "bssid", "ssid", "rss_dbm", "freq_mhz"),
                    map(list, zip(*rows)))) if rows else None
    m = make_datapack(
        participant=p.pid, mode=mode, device_info=p.phone.device_info, boot_ms=boot_ms,
        start_ms=start_ms, end_ms=end_ms, start_latlon=to_ll(lab0),
        end_latlon=to_ll(lab1) if lab1 is not None else None, building=b.building_id,
        floor=floor, readings=cols, sensors=sensors, light=light,
        steps_boot_us=t_us(phone_steps).tolist() or None, coarse_latlon=coarse)
    sid = submission_id(p.pid, start_ms, m.collectMode, boot_ms)
    # score (6.1.1), as the server computed it, in upload order
    pos = st_xy if mode == "path" and len(st_xy) else np.atleast_2d(xy0 if mode == "point"
                                                                    else walk.polyline[0])
    score = scorer.score(b, floor, pos, 3.0 if mode == "path" else 1.0)
    p.score += score
    flagged = u() < (cfg.server_flags_error if errs else cfg.server_flags_valid)
    rel = upload_path(m, tz=tz, erroneous=flagged, err_suffix=flagged and u() < 0.7)
    data = m.SerializeToString()
    broken = None
    if u() < cfg.corrupt_rate:
        data, broken = _break(rng, data)
        errs.append(("corrupt", broken))
    if (tree / rel).exists():  # same participant, same second: the server would clash too
        rel = rel.replace(".pbf", f"_{slot.order}.pbf")
    write_upload(tree, rel, data)
    if broken is None and u() < cfg.duplicate_rate:
        copy = rel.replace(".pbf", " 2.pbf")
        write_upload(tree, copy, data)
        errs.append(("duplicate", f"copy at uploads/{copy}"))
    if mode == "path" and len(walk.polyline) > 2:
        # the label is the start and the end: a walk round a corner is not where it says
        errs.append(("not_straight", f"turned {len(walk.polyline) - 2} corner(s) between "
                                     f"its labels"))
    # truth
    truth.submissions.append({
        "submission_id": sid, "participant_id": p.pid, "mode": mode,
        "building_id": b.building_id, "floor": floor, "start_ms": start_ms,
        "end_ms": end_ms, "file": f"uploads/{rel}", "server_erroneous": flagged,
        "device_info": p.phone.device_info, "phone_id": p.phone.phone_id,
        "errors": ",".join(sorted({e[0] for e in errs})) or None,
        "score": float(score),
        "route_x_m": (walk.polyline[:, 0] if walk else xy0[:1]).tolist(),
        "route_y_m": (walk.polyline[:, 1] if walk else xy0[1:]).tolist(),
        "speed_m_s": walk.speed_m_s if walk else None,
        "step_length_m": walk.step_len_m if walk else None,
        "n_true_steps": int(len(st_t)),
        "valid": all(e[0] == "duplicate" for e in errs)})
    for e in errs:
        truth.errors.append({"submission_id": sid, "file": f"uploads/{rel}",
                             "kind": e[0], "detail": e[1]})
    for k, bssid, tu, x, y, rss in rtruth:
        truth.readings.append((sid, k, bssid, boot_ms + tu / 1000, x, y, b.building_id,
                               floor, rss))
    for tk, (x, y) in zip(st_t, st_xy):
        truth.steps.append((sid, start_ms + tk * 1000, float(x), float(y), b.building_id,
                            floor))
    if p.kind == "borderline" and p.score >= cfg.reward_threshold and u() > 0.25:
        p.stopped = True


def _run_site(rng, cfg: SimConfig, out: Path, *, origin=site.CAMPUS_LATLON, prefix: str = ""
              ) -> tuple[list, dict, list, Truth, int]:
    """One campus: its buildings, APs, participants and every upload (written under
    ``out/uploads``), drawn from ``rng``; returns (buildings, aps, people, truth, uploads)."""
    tz = ZoneInfo(cfg.timezone)
    buildings = site.make_campus(rng, cfg.n_buildings, (cfg.floors_min, cfg.floors_max),
                                 origin=origin, prefix=prefix)
    rp = radio.RadioParams()
    aps = {b.building_id: radio.make_aps(rng, b, rp) for b in buildings}
    people = _participants(rng, cfg, tz)
    slots = _plan(rng, cfg, people, buildings)
    scorer = _Scorer()
    truth = Truth()
    tree = out / "uploads"
    history: dict[str, list[float]] = {}
    n_written = 0
    for slot in slots:
        if slot.who.stopped:
            continue
        _simulate_upload(rng, cfg, slot, aps[slot.building.building_id], rp, scorer, truth,
                         history, tree, tz)
        n_written += 1
    return buildings, aps, people, truth, n_written


def site_origin(index: int) -> tuple[float, float]:
    """The centre (lat, lon, degrees) of a city's site ``index``: a grid of sites 1.5 km apart
    (10 to a row) north-east of the default campus."""
    lat0, lon0 = site.CAMPUS_LATLON
    frame = site.LocalFrame(lat0, lon0)
    lat, lon = frame.to_latlon(np.array((index % 10) * 1500.0), np.array((index // 10) * 1500.0))
    return float(lat), float(lon)


@dataclass(frozen=True)
class _SiteJob:
    out: str
    cfg: SimConfig
    index: int
    seed: np.random.SeedSequence


def _simulate_site(job: _SiteJob):
    """One site of a city (a unit of an engine): its uploads are written, the rest returned
    (truth as Arrow tables, cheap to send)."""
    rng = np.random.default_rng(job.seed)
    buildings, aps, people, truth, n = _run_site(
        rng, job.cfg, Path(job.out), origin=site_origin(job.index),
        prefix=f"S{job.index + 1:03d}-")
    return buildings, aps, people, _truth_tables(truth), n


def simulate(out: str | Path, cfg: SimConfig = SimConfig(), *, overwrite: bool = False,
             engine=None,
             progress: bool | None = False) -> dict:
    """Write a simulated campaign into ``out`` (see the module docstring); return a summary.

    With ``cfg.n_sites > 1`` the campaign is a city of independent sites (each its own
    campus and participants, seeded from ``cfg.seed`` and the site's number), simulated on
    ``engine`` (an open :class:`~fpkit.engine.Engine` or a name,
    :func:`fpkit.engine.open_engine`); the files are
    the same on any engine.

    Raises
    ------
    SimError
        ``out`` holds anything but an earlier simulation, or an earlier simulation without
        ``overwrite=True`` (:func:`fpkit.outputs.prepare_output_dir`).
    """
    out = Path(out)
    if cfg.n_sites < 1:
        raise SimError(f"n_sites must be at least 1, not {cfg.n_sites}")
    # an earlier simulation is recognised by its marker, or (older ones) by truth/config.json
    prepare_output_dir(out, command="simulate", overwrite=overwrite, error=SimError,
                       legacy=lambda d: (d / "truth" / "config.json").is_file())
    t_start = time.perf_counter()
    tz = ZoneInfo(cfg.timezone)
    rp = radio.RadioParams()
    if cfg.n_sites == 1:
        rng = np.random.default_rng(cfg.seed)
        buildings, aps, people, truth, n_written = _run_site(rng, cfg, out)
        tables = _truth_tables(truth)
    else:
        from fpkit.engine import open_engine
        seeds = np.random.SeedSequence(cfg.seed).spawn(cfg.n_sites + 1)
        jobs = [_SiteJob(str(out), cfg, i, seeds[i]) for i in range(cfg.n_sites)]
        with open_engine(engine) as eng:
            sites = eng.map(_simulate_site, jobs, desc="simulate", unit="site",
                            progress=progress)
        buildings = [b for s in sites for b in s[0]]
        aps = {k: v for s in sites for k, v in s[1].items()}
        people = [p for s in sites for p in s[2]]
        tables = {k: pa.concat_tables([s[3][k] for s in sites], promote_options="default")
                  for k in sites[0][3]}
        n_written = sum(s[4] for s in sites)
        rng = np.random.default_rng(seeds[-1])
    summary = _write_side_files(out, cfg, buildings, aps, people, tables, tz, rng, rp)
    summary.update({"uploads": n_written, "seconds": round(time.perf_counter() - t_start, 2),
                    "out": str(out)})
    log.info("simulated %s uploads into %s in %.1f s", n_written, out, summary["seconds"])
    return summary


def _break(rng, data: bytes) -> tuple[bytes, str]:
    """A truncated or corrupted upload that cannot be decoded (checked)."""
    for _ in range(200):
        if rng.uniform() < 0.6:
            cut = int(rng.integers(len(data) // 3, len(data) - 1))
            bad, what = data[:cut], f"truncated at byte {cut} of {len(data)}"
        else:
            i = int(rng.integers(10, len(data) - 10))
            bad = data[:i] + bytes(rng.integers(0, 256, 8, dtype=np.uint8)) + data[i + 8:]
            what = f"8 bytes overwritten at byte {i}"
        msg, _ = parse_header(bad)
        if msg is None or check_message(msg) is not None:
            return bad, what
    return data[: len(data) // 2], "truncated"


def _truth_tables(truth: Truth) -> dict[str, pa.Table]:
    """The truth's submissions, readings, steps and errors as Arrow tables (no lat/lon yet)."""
    rd = pa.table(dict(zip(["submission_id", "scan_num", "bssid", "t_ms", "x_m", "y_m",
                            "building_id", "floor", "true_rss_dbm"],
                           map(list, zip(*truth.readings)))) if truth.readings else {})
    st = pa.table(dict(zip(["submission_id", "t_ms", "x_m", "y_m", "building_id", "floor"],
                           map(list, zip(*truth.steps)))))
    errs = pa.Table.from_pylist(truth.errors) if truth.errors else pa.table(
        {"submission_id": pa.array([], pa.string()), "file": pa.array([], pa.string()),
         "kind": pa.array([], pa.string()), "detail": pa.array([], pa.string())})
    return {"submissions": pa.Table.from_pylist(truth.submissions), "readings": rd,
            "steps": st, "errors": errs}


def _write_side_files(out, cfg, buildings, aps, people, tables, tz, rng, rp) -> dict:
    (out / "truth").mkdir(parents=True, exist_ok=True)
    (out / "site.geojson").write_text(json.dumps(site.site_geojson(buildings), indent=1) + "\n")
    lines = ["participant_id,registered_at,recruitment,department"]
    for p in sorted(people, key=lambda p: p.registered_s):
        t = dt.datetime.fromtimestamp(round(p.registered_s), tz).replace(tzinfo=None)
        lines.append(f"{p.pid},{t.isoformat()},{p.recruitment},{p.department}")
    (out / "participants.csv").write_text("\n".join(lines) + "\n")
    (out / "campaign.toml").write_text(
        '[campaign]\nname = "fpkit simulated campaign"\n'
        f'timezone = "{cfg.timezone}"\n'
        'campus_ssids = ' + json.dumps(list(radio.CAMPUS_SSIDS + radio.EXTRA_SSIDS)) + "\n"
        f'start_date = "{cfg.start_date}"\nend_date = "{cfg.end_date}"\n\n'
        f"[scoring]\nreward_threshold = {cfg.reward_threshold}\n")
    (out / "truth" / "floor_graphs.json").write_text(json.dumps(site.floor_graphs(buildings)))

    by_id = {b.building_id: b for b in buildings}

    def frame_latlon(bid, x, y):
        return by_id[bid].frame.to_latlon(np.asarray(x, float), np.asarray(y, float))

    def with_latlon(t: pa.Table) -> pa.Table:
        if t.num_rows == 0:
            return t.append_column("lat_deg", pa.array([], pa.float64())).append_column(
                "lon_deg", pa.array([], pa.float64()))
        lat = np.empty(t.num_rows)
        lon = np.empty(t.num_rows)
        enc = pc.dictionary_encode(t.column("building_id")).combine_chunks()
        codes = enc.indices.to_numpy(zero_copy_only=False)
        x, y = t.column("x_m").to_numpy(), t.column("y_m").to_numpy()
        for i, b in enumerate(enc.dictionary.to_pylist()):
            k = codes == i
            lat[k], lon[k] = frame_latlon(b, x[k], y[k])
        return t.append_column("lat_deg", pa.array(lat)).append_column("lon_deg", pa.array(lon))

    subs = tables["submissions"]
    pq.write_table(subs, out / "truth" / "submissions.parquet")
    pq.write_table(with_latlon(tables["readings"]), out / "truth" / "readings.parquet")
    pq.write_table(with_latlon(tables["steps"]), out / "truth" / "steps.parquet")
    pq.write_table(pa.Table.from_pylist([
        {"phone_id": p.phone.phone_id, "participant_id": p.pid,
         "device_info": p.phone.device_info, "gain_a": p.phone.gain,
         "offset_b_db": p.phone.offset_db, "threshold_dbm": p.phone.threshold_dbm,
         "accel_hz": p.phone.accel_hz, "scan_interval_s": p.phone.scan_interval_s,
         "throttled": p.phone.throttled, "recruitment": p.recruitment, "behaviour": p.kind,
         "final_score": p.score} for p in people]), out / "truth" / "phones.parquet")
    ap_rows = []
    for bid, a in aps.items():
        for i in range(len(a.bssid)):
            ap_rows.append({"bssid": a.bssid[i], "ssid": a.ssid[i] or None,
                            "freq_mhz": int(a.freq[i]), "building_id": bid,
                            "floor": int(a.floor[i]), "x_m": float(a.x[i]),
                            "y_m": float(a.y[i])})
    pq.write_table(pa.Table.from_pylist(ap_rows), out / "truth" / "aps.parquet")
    pq.write_table(tables["errors"], out / "truth" / "errors.parquet")
    n_test = _test_set(out, cfg, buildings, aps, rng, rp, with_latlon)
    (out / "truth" / "config.json").write_text(json.dumps(asdict(cfg), indent=1))
    return {"submissions": subs.num_rows, "test_fingerprints": n_test,
            "participants": len(people)}


def _test_set(out, cfg, buildings, aps, rng, rp, with_latlon) -> int:
    """One scan at each test spot by each of three phones that took no part (Sec. 6.4.2).

    Spots: near landmarks (corridor junctions, ends and doors along the corridor) on
    ``test_floors_per_building`` floors of every building.
    """
    test_phones = [phones.draw_phone(rng, f"test{i}", d) for i, d in
                   enumerate(phones.TEST_PHONES)]
    rows = []
    fp = 0
    for b in buildings:
        floors = b.floors[: cfg.test_floors_per_building]
        landmarks = np.array([(x, b.corridor_y) for x in b.cross_xs()]
                             + [(3.0, b.corridor_y), (b.width_m - 3.0, b.corridor_y)]
                             + [(x, b.corridor_y + s * 1.6) for x in
                                np.arange(6, b.width_m - 3, b.room_w_m * 2) for s in (-1, 1)])
        for floor in floors:
            pick = rng.choice(len(landmarks), min(cfg.test_spots_per_floor, len(landmarks)),
                              replace=False)
            for spot in landmarks[pick]:
                xy = spot + rng.normal(0, 0.5, 2)
                mean = radio.true_rss(aps[b.building_id], b, rp, xy[None], np.array([floor]))[0]
                for ph in test_phones:
                    obs = mean + rng.normal(0, rp.noise_db, mean.shape)
                    rep = np.round(ph.gain * obs + ph.offset_db)
                    heard = np.flatnonzero(rep > ph.threshold_dbm)
                    for h in heard:
                        rows.append({"fp_id": f"T{fp:05d}", "building_id": b.building_id,
                                     "floor": floor, "device_model": ph.device_info.split(",")[1],
                                     "bssid": aps[b.building_id].bssid[h],
                                     "rss_dbm": int(rep[h]), "x_m": float(xy[0]),
                                     "y_m": float(xy[1])})
                    fp += 1
    t = with_latlon(pa.Table.from_pylist(rows))
    pq.write_table(t, out / "test.parquet")
    pq.write_table(pa.Table.from_pylist([
        {"device_model": ph.device_info.split(",")[1], "device_info": ph.device_info,
         "gain_a": ph.gain, "offset_b_db": ph.offset_db} for ph in test_phones]),
        out / "truth" / "test_phones.parquet")
    return fp

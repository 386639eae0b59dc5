"""Simulated walking: paths on the floor graph, step times, a hand-held accelerometer, and the
phone's own step detector.

A step event is the start of the swing phase of either foot (thesis Sec. 6.1.4). For a step of
period ``T`` starting at ``t_k`` the vertical acceleration of a hand-held phone (world frame) is
modelled as a dip while the body falls after toe-off and a sharp rise at heel strike::

    a_v(t) = -A1 g((t - t_k - 0.25 T) / 0.12 T) + A2 g((t - t_k - 0.62 T) / 0.10 T)

(``g`` a unit Gaussian bump, ``A1`` ~ 1.5, ``A2`` ~ 3.5 m/s^2), plus a forward sway at the
stride frequency, gravity, a phone held at a random pitch and roll that wobbles slowly, and
sensor noise; sampled at the phone's rate with timestamp jitter and the odd dropped sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

G = 9.80665


@dataclass
class Walk:
    polyline: np.ndarray     # (k, 2) metres, start first (the true walked route)
    step_t: np.ndarray       # (n,) s from the walk's start, true step events
    step_xy: np.ndarray      # (n, 2) where each step event happened
    duration_s: float
    speed_m_s: float
    step_len_m: float
    step_dur: np.ndarray     # (n,) s each step takes (a pause is standing after a step, not in it)

    def progress_knots(self) -> tuple[np.ndarray, np.ndarray]:
        """(t_s, arc length m) knots of the true position: step k covers its length between
        ``step_t[k]`` and ``step_t[k] + step_dur[k]``; the walker stands between steps."""
        n = len(self.step_t)
        t = np.column_stack([self.step_t, self.step_t + self.step_dur]).ravel()
        s = np.column_stack([np.arange(n), np.arange(1, n + 1)]).ravel() * self.step_len_m
        return np.r_[t, max(self.duration_s, t[-1])], np.r_[s, s[-1]]


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    """z component of the cross product of two plane vectors."""
    return float(a[0] * b[1] - a[1] * b[0])


def corridor_route(rng: np.random.Generator, nodes: np.ndarray, edges: np.ndarray,
                   length_m: float, turn: bool) -> np.ndarray:
    """A walk along corridors of about ``length_m``: straight, or with one turn at a junction."""
    adj: dict[int, list[int]] = {}
    for u, v in edges:
        adj.setdefault(int(u), []).append(int(v))
        adj.setdefault(int(v), []).append(int(u))
    best = None
    for _ in range(30):
        cur = int(rng.integers(len(nodes)))
        route = [cur]
        prev = None
        dist = 0.0
        turned = False
        while dist < length_m:
            nbrs = [n for n in adj[cur] if n != prev]
            if not nbrs:
                break
            if prev is not None:
                d0 = nodes[cur] - nodes[prev]
                straight = [n for n in nbrs if abs(_cross(d0, nodes[n] - nodes[cur])) < 1e-6
                            and np.dot(d0, nodes[n] - nodes[cur]) > 0]
                others = [n for n in nbrs if n not in straight]
                if turn and not turned and others and rng.uniform() < 0.5:
                    nxt = int(rng.choice(others))
                    turned = True
                elif straight:
                    nxt = straight[0]
                else:
                    break
            else:
                nxt = int(rng.choice(nbrs))
            dist += float(np.linalg.norm(nodes[nxt] - nodes[cur]))
            prev, cur = cur, nxt
            route.append(cur)
        if best is None or abs(dist - length_m) < abs(best[1] - length_m):
            best = (route, dist)
        if dist >= 0.8 * length_m and (turned or not turn):
            break
    pts = nodes[best[0]]
    # keep only the corners (start, turns, end)
    keep = [0] + [i for i in range(1, len(pts) - 1)
                  if abs(_cross(pts[i] - pts[i - 1], pts[i + 1] - pts[i])) > 1e-6] + [len(pts) - 1]
    return pts[keep]


def along(polyline: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``s`` (m) along a polyline (clamped to its ends)."""
    seg = np.diff(polyline, axis=0)
    cum = np.r_[0, np.cumsum(np.linalg.norm(seg, axis=1))]
    s = np.clip(s, 0, cum[-1])
    x = np.interp(s, cum, polyline[:, 0])
    y = np.interp(s, cum, polyline[:, 1])
    return np.stack([x, y], -1)


def walk_steps(rng: np.random.Generator, polyline: np.ndarray, speed: float, step_len: float,
               pause: bool = False) -> Walk:
    """True step events for walking ``polyline`` at ``speed`` with ``step_len`` steps.

    The walker starts still (first step after 0.3-0.8 s), keeps the cadence with 3% jitter,
    optionally pauses 2-5 s half-way (standing after a step; then walks 15% faster), and stops
    at the end.
    """
    length = float(np.linalg.norm(np.diff(polyline, axis=0), axis=1).sum())
    n = max(int(round(length / step_len)), 1)
    period = step_len / speed
    dur = period * rng.normal(1.0, 0.03, n)
    dt = dur.copy()
    if pause and n > 6:
        k = n // 2
        dt[k] += rng.uniform(2.0, 5.0)
        dur[k + 1:] /= 1.15
        dt[k + 1:] = dur[k + 1:]
    t = rng.uniform(0.3, 0.8) + np.r_[0, np.cumsum(dt[:-1])]
    s = np.arange(n) * (length / n)
    duration = float(t[-1] + dur[-1] + rng.uniform(0.3, 1.0))
    return Walk(polyline, t, along(polyline, s), duration, speed, length / n, dur)


def accelerometer(rng: np.random.Generator, step_t: np.ndarray, duration_s: float, rate_hz: float,
                  walking: bool) -> tuple[np.ndarray, np.ndarray]:
    """(t_s, xyz m/s^2) of a hand-held phone's accelerometer, gravity included."""
    n = int(duration_s * rate_hz)
    t = np.arange(n) / rate_hz + rng.uniform(0, 1 / rate_hz)
    t = t + rng.normal(0, 0.002, n)
    keep = rng.uniform(size=n) > 0.01
    t = np.sort(t[keep])
    av = np.zeros_like(t)
    afwd = np.zeros_like(t)
    if walking and len(step_t):
        period = np.median(np.diff(step_t)) if len(step_t) > 1 else 0.55
        # how firmly the phone is held varies a lot between people (real |a| std 0.8-4 m/s^2)
        style = rng.lognormal(0.0, 0.45)
        a1, a2 = style * rng.uniform(1.0, 2.0), style * rng.uniform(2.5, 4.5)
        for tk in step_t:
            # the vertical-load peak of the loading response ends the double support, when
            # the trailing foot starts its swing (the step event); lowest load mid-swing
            av += a2 * np.exp(-0.5 * ((t - tk + 0.05 * period) / (0.10 * period)) ** 2)
            av += -a1 * np.exp(-0.5 * ((t - tk - 0.45 * period) / (0.12 * period)) ** 2)
        afwd = 0.8 * np.sin(np.pi * (t - step_t[0]) / period) * ((t > step_t[0]) &
                                                                 (t < step_t[-1] + period))
    pitch = rng.uniform(0.5, 1.1) + 0.05 * np.sin(2 * np.pi * t / rng.uniform(3, 8))
    roll = rng.normal(0, 0.1) + 0.03 * np.sin(2 * np.pi * t / rng.uniform(2, 6))
    # specific force in the world frame: gravity reaction + motion
    fz = G + av
    fx = afwd
    cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    # phone axes: y along the screen up, z out of the screen (pitched back by `pitch`)
    ax = fz * sp * sr + rng.normal(0, 0.08, t.size)
    ay = fz * sp * cr + fx * cp + rng.normal(0, 0.08, t.size)
    az = fz * cp * cr - fx * sp + rng.normal(0, 0.08, t.size)
    tremor = 0.15 if walking else 0.03
    xyz = np.stack([ax, ay, az], -1) + rng.normal(0, tremor, (t.size, 3))
    return t, xyz


def swinging_arm(rng: np.random.Generator, step_t: np.ndarray, duration_s: float,
                 rate_hz: float, *, swing_rad: float = 0.4, body_ms2: float = 2.0,
                 arm_m: float = 0.6, noise: float = 0.1) -> tuple[np.ndarray, np.ndarray,
                                                                 np.ndarray]:
    """(t_s, accelerometer xyz m/s^2, gyroscope xyz rad/s) of a phone swinging in the hand.

    The arm is a pendulum of length ``arm_m`` from the shoulder, one swing cycle per stride:
    ``theta(t) = swing_rad * cos(pi * phi(t))``, with ``phi`` the step phase (``k`` at the
    ``k``-th step event, linear between), so the arm is at an extreme at each step event (double
    support) and passes the bottom mid-step. The body's vertical acceleration is
    ``body_ms2 * cos(2 pi phi)`` (load peak at the step event) and its forward acceleration half
    that, a quarter step later. The specific force (the phone's acceleration plus the gravity
    reaction) is rotated into the phone's frame, which turns with the arm about its lateral
    ``y`` axis; the gyroscope reads ``dtheta/dt`` about ``y``. Both sensors get white noise
    (``noise`` m/s^2 and a fifth of it rad/s). The centripetal ``arm_m * theta'^2`` peaks
    mid-step, when the body's vertical load is lowest: for swings near
    ``sqrt(body_ms2 / arm_m) * T / pi`` rad (step period ``T`` s) the magnitude's step-frequency
    components cancel, which is what :func:`fpkit.processing.steps.gyro_steps` is for.
    """
    step_t = np.asarray(step_t, dtype=float)
    fine = np.arange(0.0, duration_s, 0.002)
    if len(step_t) > 1:
        k = np.arange(len(step_t), dtype=float)
        period = float(np.median(np.diff(step_t)))
        tt = np.r_[step_t[0] - period, step_t, step_t[-1] + period]
        phi = np.interp(fine, tt, np.r_[-1.0, k, k[-1] + 1.0])
        # from half a step before the first event to half a step after the last: one load
        # peak per step event
        moving = (phi > -0.5) & (phi < k[-1] + 0.5)
    else:
        phi, moving = np.zeros_like(fine), np.zeros(len(fine), dtype=bool)
    theta = swing_rad * np.cos(np.pi * phi) * moving
    d1 = np.gradient(theta, fine)
    d2 = np.gradient(d1, fine)
    # phone relative to the shoulder: arm_m * (sin theta, -cos theta) in (forward, up)
    fx = arm_m * (d2 * np.cos(theta) - d1 ** 2 * np.sin(theta))
    fz = arm_m * (d2 * np.sin(theta) + d1 ** 2 * np.cos(theta)) + G
    fz += body_ms2 * np.cos(2 * np.pi * phi) * moving
    fx += 0.5 * body_ms2 * np.sin(2 * np.pi * phi) * moving
    n = int(duration_s * rate_hz)
    t = np.sort(np.arange(n) / rate_hz + rng.normal(0, 0.002, n).clip(-0.4 / rate_hz,
                                                                      0.4 / rate_hz))
    t = t[(t >= 0) & (t < fine[-1])]
    th = np.interp(t, fine, theta)
    c, s = np.cos(th), np.sin(th)
    wx, wz = np.interp(t, fine, fx), np.interp(t, fine, fz)
    acc = np.column_stack([c * wx + s * wz, np.zeros_like(t), -s * wx + c * wz])
    acc += rng.normal(0, noise, acc.shape)
    gyro = np.column_stack([np.zeros_like(t), np.interp(t, fine, d1), np.zeros_like(t)])
    gyro += rng.normal(0, noise / 5, gyro.shape)
    return t, acc, gyro


def phone_step_events(rng: np.random.Generator, step_t: np.ndarray, miss: float = 0.05
                      ) -> np.ndarray:
    """The phone's step detector: fires 0.15-0.35 s after the step event (near heel strike),
    needs the first one or two steps to start, and misses about ``miss`` of the rest."""
    if len(step_t) == 0:
        return step_t
    skip = int(rng.integers(0, 3))
    keep = rng.uniform(size=len(step_t)) > miss
    keep[:skip] = False
    return np.sort(step_t[keep] + rng.uniform(0.15, 0.35, keep.sum()))


def heading_rate(walk: Walk, t_s: np.ndarray, turn_s: float = 0.8) -> np.ndarray:
    """The walker's rate of turn at times ``t_s`` (s), rad/s counter-clockwise: the route's
    direction at the walker's true position, each corner taken over about ``turn_s`` seconds
    (a Gaussian of that width smooths the heading)."""
    seg = np.diff(walk.polyline, axis=0)
    heads = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
    cum = np.r_[0.0, np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))]
    kt, ks = walk.progress_knots()
    dt = 0.02
    grid = np.arange(-2.0, max(walk.duration_s, float(np.max(t_s, initial=0.0))) + 2.0, dt)
    s = np.interp(grid, kt, ks)
    h = heads[np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(heads) - 1)]
    sigma = turn_s / 2.0 / dt
    x = np.arange(-int(4 * sigma), int(4 * sigma) + 1)
    kern = np.exp(-0.5 * (x / sigma) ** 2)
    hs = np.convolve(np.pad(h, len(x) // 2, mode="edge"), kern / kern.sum(), mode="valid")
    return np.interp(t_s, grid, np.gradient(hs, dt))


def gyroscope(rng: np.random.Generator, walk: Walk, t_s: np.ndarray, acc_t: np.ndarray,
              acc_xyz: np.ndarray, noise: float = 0.03) -> np.ndarray:
    """(m, 3) rad/s of the phone's gyroscope at ``t_s``, phone axes: the walker's turns about
    the vertical (the accelerometer's gravity direction, averaged over a second), the sway of
    each stride (about 0.3 rad/s) and white noise of ``noise`` rad/s."""
    k = max(int(round(1.0 / max(np.median(np.diff(acc_t)), 1e-3))), 1)
    g = np.column_stack([np.convolve(np.pad(acc_xyz[:, i], k // 2 + 1, mode="edge"),
                                     np.ones(k) / k, mode="same")[k // 2 + 1:-(k // 2 + 1)]
                         for i in range(3)])
    up = np.column_stack([np.interp(t_s, acc_t, g[:, i]) for i in range(3)])
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    w = heading_rate(walk, t_s)[:, None] * up
    if len(walk.step_t) > 1:
        period = 2.0 * float(np.median(np.diff(walk.step_t)))
        on = (t_s > walk.step_t[0]) & (t_s < walk.step_t[-1] + period / 2)
        phase = 2 * np.pi * (t_s - walk.step_t[0]) / period
        w += (on * np.array([[0.25], [0.15], [0.3]]) * np.sin(phase + np.array(
            [[0.0], [1.3], [2.1]]))).T
    return w + rng.normal(0, noise, (len(t_s), 3))

"""Site-survey planning: floor graphs, the path utility against the dense formula, the planners
(exact against brute-force enumeration, constraints, determinism), several walkers and
`fpkit plan-survey`."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from fpkit import gp
from fpkit.buildings import Building
from fpkit.cli import main
from fpkit.survey import plan
from fpkit.survey.graph import FloorGraph, GraphError, graph_from_json, grid_graph
from fpkit.survey.planners import (
    GAParams,
    PlanError,
    SurveyProblem,
    check_walk,
    crossover,
    held_karp,
    mutate,
    plan_walkers,
)
from fpkit.survey.utility import PathUtility, walk_samples

K = gp.Kernel(50.0, 8.0, 10.0)


def grid(nx: int, ny: int, step: float = 2.5) -> FloorGraph:
    ids = list(range(nx * ny))
    xy = np.array([[(i % nx) * step, (i // nx) * step] for i in ids])
    edges = [(i, i + 1) for i in ids if i % nx < nx - 1] + [(i, i + nx) for i in ids
                                                            if i < nx * (ny - 1)]
    return FloorGraph(ids, xy, edges, [step] * len(edges))


def all_walks(g: FloorGraph, s: int, ends: set, budget: float):
    """Every walk from s ending in ``ends`` within the budget (brute force)."""
    out = []

    def rec(w, left):
        if w[-1] in ends:
            out.append(list(w))
        for nb in g.neighbors[w[-1]]:
            L = g.edge_length(w[-1], nb)
            if L <= left + 1e-9 and g.dist[nb, min(ends, key=lambda e: g.dist[nb, e])] \
                    <= left - L + 1e-9:
                w.append(int(nb))
                rec(w, left - L)
                w.pop()
    rec([s], budget)
    return out


# ---- graphs ------------------------------------------------------------------------------

def test_grid_graph_respects_the_outline():
    # an L-shaped room: the notch has no vertices and no edge crosses it
    ring = np.array([[0, 0], [10, 0], [10, 5], [5, 5], [5, 10], [0, 10], [0, 0]], float)
    b = Building("L", "L room", (1,), None, ring)
    g = grid_graph(b, 2.0, floor=1)
    assert b.contains(g.xy[:, 0], g.xy[:, 1]).all()
    assert not ((g.xy[:, 0] > 5.5) & (g.xy[:, 1] > 5.5)).any()
    mid = (g.xy[g.edges[:, 0]] + g.xy[g.edges[:, 1]]) / 2
    assert b.contains(mid[:, 0], mid[:, 1]).all()
    assert np.allclose(g.length_m, 2.0)
    # shortest paths: Manhattan distances on a connected grid
    i, j = g.nearest(1, 1), g.nearest(1, 9)
    assert g.dist[i, j] == pytest.approx(8.0)
    p = g.shortest(i, j)
    assert p[0] == i and p[-1] == j and g.walk_length(p) == pytest.approx(8.0)


def test_graph_from_json_and_its_errors(tmp_path):
    g = graph_from_json({"nodes": [{"id": "a", "x_m": 0, "y_m": 0},
                                   {"id": "b", "x_m": 3, "y_m": 4}], "edges": [["a", "b"]]})
    assert g.length_m.tolist() == [5.0] and g.index("b") == 1
    with pytest.raises(GraphError, match="does not join two known node ids"):
        graph_from_json({"nodes": [{"id": 0, "x_m": 0, "y_m": 0}], "edges": [[0, 7]]})
    with pytest.raises(GraphError, match="same position"):
        graph_from_json({"nodes": [{"id": 0, "x_m": 0, "y_m": 0},
                                   {"id": 1, "x_m": 0, "y_m": 0}], "edges": [[0, 1]]})
    with pytest.raises(GraphError, match="expected"):
        graph_from_json({"nodes": [{"id": 0}], "edges": []})
    bad = tmp_path / "g.json"
    bad.write_text("{nope")
    with pytest.raises(GraphError, match="not valid JSON"):
        graph_from_json(bad)
    with pytest.raises(GraphError, match="no vertex with id"):
        g.index("zz")


def test_graph_from_geojson_lines():
    from fpkit.geo import LocalFrame
    from fpkit.survey.graph import graph_from_geojson
    frame = LocalFrame(43.26, -79.92)
    ring = np.array([[0, 0], [20, 0], [20, 10], [0, 10], [0, 0]], float)
    b = Building("B", "b", (1,), frame, ring)
    pts = np.array([[1, 1], [11, 1], [11, 6], [1, 1]], float)      # a triangle of corridors
    lat, lon = frame.to_latlon(pts[:, 0], pts[:, 1])
    gj = {"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": {
        "type": "LineString", "coordinates": [[a, c] for a, c in zip(lon, lat)]}}]}
    g = graph_from_geojson(gj, b, 1)
    assert g.n == 3 and len(g.edges) == 3
    assert sorted(np.round(g.length_m, 6)) == pytest.approx([5.0, 10.0, float(np.hypot(10, 5))])
    assert np.allclose(g.latlon[:, 0], lat[:3]) or np.allclose(sorted(g.latlon[:, 0]),
                                                              sorted(lat[:3]))


# ---- utility -----------------------------------------------------------------------------

def test_samples_every_d_metres_along_the_whole_walk():
    g = graph_from_json({"nodes": [{"id": 0, "x_m": 0, "y_m": 0}, {"id": 1, "x_m": 1.2,
                                                                   "y_m": 0},
                                   {"id": 2, "x_m": 1.2, "y_m": 1.0}],
                         "edges": [[0, 1], [1, 2]]})
    s = walk_samples(g, [0, 1, 2], 0.5)
    # arc lengths 0, .5, 1, 1.5, 2 and the end 2.2
    assert np.allclose(s, [[0, 0], [0.5, 0], [1.0, 0], [1.2, 0.3], [1.2, 0.8], [1.2, 1.0]])
    back = walk_samples(g, [0, 1, 0], 0.5)          # a revisited stretch is sampled again
    assert len(back) == 6 and np.allclose(back[-1], [0, 0])


@pytest.mark.parametrize("step", [2.5, 2.2])         # lattice and general graphs
def test_utility_equals_the_dense_formula(step):
    g = grid(4, 3, step)
    rng = np.random.default_rng(3)
    pilot = rng.uniform(0, 3 * step, (6, 2))
    u = PathUtility(g, K, pilot_xy=pilot)
    assert u.lattice == (step == 2.5)
    walks = [[0, 1, 2, 6, 5, 1, 0], [0, 4, 8, 9, 10, 11], [5], [0, 1, 0, 1, 0]]
    vals = u.gains(walks)
    for w, val in zip(walks, vals):
        s = walk_samples(g, w, 0.5)
        dense = K.mutual_information(g.xy, np.vstack([s, pilot]))
        assert u.base_nats + val == pytest.approx(dense, rel=1e-7)
        assert u(w) == pytest.approx(u.dense(w), rel=1e-7)
    assert u.base_nats == pytest.approx(K.mutual_information(g.xy, pilot), rel=1e-9)
    # on a lattice a tour and its reverse sample the same places
    if u.lattice:
        assert u.gain([0, 1, 2, 6, 5, 1, 0]) == pytest.approx(u.gain([0, 1, 5, 6, 2, 1, 0]))
    # several walks together (5.2.1)
    s = np.vstack([walk_samples(g, w, 0.5) for w in walks[:2]] + [pilot])
    assert u.base_nats + u.joint_gain(walks[:2]) == pytest.approx(
        K.mutual_information(g.xy, s), rel=1e-7)
    # custom targets
    t = rng.uniform(0, 5, (9, 2))
    ut = PathUtility(g, K, pilot_xy=pilot, target_xy=t)
    assert ut(walks[1]) == pytest.approx(gp.mutual_information(
        t, np.vstack([walk_samples(g, walks[1], 0.5), pilot]), **K.params, noise=K.noise),
        rel=1e-7)


# ---- planners ----------------------------------------------------------------------------

def test_held_karp_is_the_shortest_order():
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 10, (7, 2))
    d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))
    best = min(itertools.permutations([1, 2, 3, 4, 5]),
               key=lambda o: d[0, o[0]] + sum(d[a, b] for a, b in zip(o[:-1], o[1:]))
               + d[o[-1], 6])
    o = held_karp(d, 0, 6, [1, 2, 3, 4, 5])
    cost = lambda o: sum(d[a, b] for a, b in zip(o[:-1], o[1:]))
    assert cost(o) == pytest.approx(cost([0, *best, 6]))


def test_exact_insertions_are_the_shortest_orders_with_each_candidate():
    """Insertions gives, for every candidate, the brute-force shortest order through the
    required vertices and it, for tours and open walks."""
    from fpkit.survey.orders import Insertions, order_cost
    rng = np.random.default_rng(3)
    for _ in range(8):
        p = rng.uniform(0, 10, (10, 2))
        d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))
        s, t = 0, int(rng.integers(0, 10))
        req = [v for v in rng.choice(10, 5, replace=False).tolist() if v not in (s, t)]
        ins = Insertions(d, s, t, req)
        for v in set(range(10)) - set(req) - {s, t}:
            best = min(order_cost(d, [s, *o, t]) for o in itertools.permutations(req + [v]))
            o = ins.order(v)
            assert sorted(o[1:-1]) == sorted(req + [v]) and (o[0], o[-1]) == (s, t)
            assert order_cost(d, o) == pytest.approx(best) == ins.length(v)


def test_greedy_orders_exactly_and_says_when_it_cannot():
    """Alg. 1's walks are the shortest through every vertex on the path (each round's walk
    is as long as Held-Karp's order); with no time for exact orders it falls back and says."""
    from fpkit.survey.planners import greedy
    g = grid(4, 4)
    u = PathUtility(g, K, pilot_xy=np.array([[1.0, 4.0], [6.5, 6.5]]))
    pr = SurveyProblem(g, 0, 0, 30.0, u)
    p = greedy(pr)
    assert p.message == "every order exact"
    w = p.walk
    req = sorted(set(w) - {0})
    o = held_karp(g.dist, 0, 0, req)
    assert g.walk_length(w) == pytest.approx(sum(g.dist[a, b] for a, b in zip(o[:-1], o[1:])))
    q = greedy(pr, order_time_s=0.0)
    assert "ordered by insertion + 2-opt, not exactly" in q.message


def test_the_thesis_ga_is_table_3_2_without_fpkits_additions(monkeypatch):
    """GAParams.thesis / table_3_2: tournaments of 10, 90% mutated, offspring and parents
    merged (no elite rule, immigrants, distinct-utility rule, spur or local search); seq-ga
    plans with it by default."""
    import fpkit.survey.planners as planners
    t = GAParams.table_3_2(200)
    assert (t.population, t.generations, t.tournament, t.mutation_share) == (200, 5, 10, 0.9)
    assert (t.elite_share, t.immigrant_share, t.polish, t.ils_rounds, t.distinct, t.spur) == \
        (1.0, 0.0, 0, 0, False, False)
    # a corridor has no detour for Fig. 3.2: the thesis's mutation leaves the walk alone
    line = FloorGraph([0, 1, 2, 3], np.array([[0.0, 0], [1, 0], [2, 0], [3, 0]]),
                      [(0, 1), (1, 2), (2, 3)], [1.0] * 3)
    rng = np.random.default_rng(0)
    assert mutate(line, [0, 1, 2, 3], rng, spur=False) is None
    assert mutate(line, [0, 1, 2, 3], rng) is not None
    # no immigrants: Alg. 2 makes the first population only
    g = grid(3, 3)
    u = PathUtility(g, K, pilot_xy=np.array([[1.0, 4.0]]))
    made = []
    real_init = planners.init_chromosome
    monkeypatch.setattr(planners, "init_chromosome",
                        lambda *a, **k: made.append(1) or real_init(*a, **k))
    planners.ga(SurveyProblem(g, 0, 0, 15.0, u), GAParams.thesis(population=20,
                                                                   generations=3))
    assert len(made) == 20
    seen = []
    real_ga = planners.ga
    monkeypatch.setattr(planners, "ga", lambda pr, params, **k: seen.append(params) or
                        real_ga(pr, params, **k))
    plan_walkers(g, PathUtility(g, K, pilot_xy=np.array([[1.0, 4.0]])), [0, 8], [10, 10],
                 [0, 8], method="seq-ga")
    assert seen and all(p == GAParams.thesis() for p in seen)


@pytest.mark.slow
@pytest.mark.parametrize("start,end,budget", [(0, 0, 12.5), (0, 8, 12.5), (4, 4, 15.0)])
def test_exact_equals_brute_force(start, end, budget):
    g = grid(3, 3)
    u = PathUtility(g, K, pilot_xy=np.array([[1.0, 4.0], [4.5, 0.5]]))
    pr = SurveyProblem(g, start, end, budget, u)
    walks = all_walks(g, start, {end}, budget)
    vals = u.gains(walks)
    dense_best = max(u.dense(w) for w in walks)
    for memory, order in itertools.product((None, 2, 3), ("best-first", "depth-first")):
        # the bound's programme remembering 1, 2, 3 traversals; either search order
        p = plan(pr, "exact", memory=memory, order=order)
        assert p.optimal
        assert p.utility_nats == pytest.approx(dense_best, rel=1e-7)
        assert p.gain_nats == pytest.approx(vals.max(), rel=1e-9)
        check_walk(pr, p.walk)


@pytest.mark.slow
def test_exact_utility_never_decreases_with_budget():
    g = grid(4, 3)
    u = PathUtility(g, K)
    vals = [plan(SurveyProblem(g, 0, 0, b, u), "exact").gain_nats for b in (5, 10, 15, 20)]
    assert all(b >= a - 1e-12 for a, b in zip(vals, vals[1:]))


@pytest.mark.slow
def test_every_planner_keeps_the_constraints_and_seeds_repeat():
    g = grid(5, 4)
    u = PathUtility(g, K, pilot_xy=np.array([[2.0, 2.0]]))
    pr = SurveyProblem(g, 0, 19, 30.0, u)
    for method, kw in (("greedy", {}), ("greedy-plus", {}), ("rg", {}),
                       ("ga", dict(population=30, generations=10)),
                       ("exact", dict(time_limit_s=60))):
        p = plan(pr, method, seed=7, **kw)
        check_walk(pr, p.walk)
        assert p.lengths_m[0] <= 30.0 + 1e-9 and p.gain_nats > 0
        if method != "exact":
            q = plan(pr, method, seed=7, **kw)
            assert q.walk == p.walk
    ex = plan(pr, "exact")
    ga = plan(pr, "ga", seed=1, population=60, generations=40)
    assert ex.optimal and ex.gain_nats >= ga.gain_nats - 1e-9


def _all_walks(g: FloorGraph, s: int, t: int, budget: float) -> list[list[int]]:
    """Every walk s -> t of length <= budget (vertices may repeat), by depth-first search."""
    nbrs = {v: [] for v in range(g.n)}
    for (a, b), w in zip(g.edges.tolist(), g.length_m.tolist()):
        nbrs[a].append((b, w))
        nbrs[b].append((a, w))
    out, stack = [], [([s], 0.0)]
    while stack:
        walk, length = stack.pop()
        if walk[-1] == t and len(walk) > 1:
            out.append(walk)
        for v, w in nbrs[walk[-1]]:
            if length + w <= budget + 1e-9:
                stack.append((walk + [v], length + w))
    return out


def test_exact_planner_finds_the_best_of_every_walk():
    """On a graph small enough to enumerate every walk within the budget, the exact planner's
    walk has the largest gain of all of them (not only of the heuristics' walks)."""
    g = grid(3, 3)
    u = PathUtility(g, K, pilot_xy=np.array([[5.0, 0.0]]))
    pr = SurveyProblem(g, 0, 0, 15.0, u)
    walks = _all_walks(g, 0, 0, 15.0)
    assert len(walks) > 50
    best = max(u.gains(walks))
    ex = plan(pr, "exact")
    assert ex.optimal
    assert ex.gain_nats == pytest.approx(best, rel=1e-9)
    assert plan(pr, "greedy").gain_nats <= best + 1e-9


def test_ga_operators():
    g = grid(4, 4)
    rng = np.random.default_rng(0)
    a, b = [0, 1, 5, 6, 2, 3], [0, 4, 5, 9, 10, 11, 7, 3]
    kids = crossover(a, b, rng)
    assert sorted(map(tuple, kids)) == sorted([(0, 4, 5, 6, 2, 3), (0, 1, 5, 9, 10, 11, 7, 3)])
    assert crossover([0, 1, 3], [0, 2, 3], rng) == []
    for _ in range(20):
        m = mutate(g, [0, 1, 2, 3, 7], rng)
        assert m is None or (g.is_walk(m) and m[0] == 0 and m[-1] == 7 and len(m) > 5)


def test_problem_errors():
    g = FloorGraph([0, 1, 2], np.array([[0, 0], [1, 0], [5, 5]]), [(0, 1)], [1.0])
    u = PathUtility(g, K)
    with pytest.raises(PlanError, match="not reachable"):
        SurveyProblem(g, 0, 2, 100.0, u)
    with pytest.raises(PlanError, match="below the shortest walk"):
        SurveyProblem(g, 0, 1, 0.5, u)
    with pytest.raises(PlanError, match="unknown method"):
        plan(SurveyProblem(g, 0, 1, 3.0, u), "annealing")


@pytest.mark.slow
def test_several_walkers_from_depots():
    g = grid(6, 3)
    u = PathUtility(g, K)
    depots = [0, 17]
    budgets = [25.0, 10.0]
    params = GAParams(population=30, generations=10)
    seq = plan_walkers(g, u, [0, 17], budgets, depots, method="seq-ga", params=params, seed=2)
    joint = plan_walkers(g, u, [0, 17], budgets, depots, method="joint-ga", params=params,
                         seed=2)
    for p in (seq, joint):
        assert len(p.walks) == 2
        for w, s, b in zip(p.walks, [0, 17], budgets):
            assert w[0] == s and w[-1] in depots and g.is_walk(w)
            assert g.walk_length(w) <= b + 1e-9
        assert p.gain_nats == pytest.approx(u.joint_gain(p.walks))
        assert sum(p.walk_gains) == pytest.approx(p.gain_nats)
        # the gain of both walks, from the dense GP formula instead of the planner's utility
        samples = np.vstack([walk_samples(g, w, u.spacing_m) for w in p.walks])
        dense = K.mutual_information(u.target_xy, samples, given_xy=u.pilot_xy
                                      if len(u.pilot_xy) else None)
        assert p.gain_nats == pytest.approx(dense, rel=1e-6)
    again = plan_walkers(g, u, [0, 17], budgets, depots, method="joint-ga", params=params,
                         seed=2)
    assert again.walks == joint.walks
    # the joint planner starts from SEQ-ALLOC-GA as the thesis ran it (same seed): never below
    thesis = plan_walkers(g, u, [0, 17], budgets, depots, method="seq-ga", seed=2)
    assert plan_walkers(g, u, [0, 17], budgets, depots, seed=2).gain_nats >= \
        thesis.gain_nats - 1e-9


# ---- the command line --------------------------------------------------------------------

def _files(tmp_path):
    nodes = [{"id": i, "x_m": (i % 4) * 2.5, "y_m": (i // 4) * 2.5} for i in range(12)]
    edges = [[i, i + 1] for i in range(12) if i % 4 < 3] + [[i, i + 4] for i in range(8)]
    (tmp_path / "graph.json").write_text(json.dumps({"nodes": nodes, "edges": edges}))
    (tmp_path / "pilot.csv").write_text("x_m,y_m\n1.0,1.0\n6.0,4.0\n")


@pytest.mark.slow
def test_cli_plan_survey_without_a_dataset(tmp_path, capsys):
    _files(tmp_path)
    out = tmp_path / "out"
    args = ["plan-survey", "--graph", str(tmp_path / "graph.json"), "--pilot",
            str(tmp_path / "pilot.csv"), "--variance", "50", "--lengthscale", "8", "--noise",
            "10", "--budget", "15", "--start", "0", "--end", "0", "--method", "exact",
            "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "optimal: yes (proved)" in text and "lower)" in text
    doc = json.loads((out / "plan.json").read_text())
    assert doc["method"] == "exact" and doc["optimal"] is True
    w = doc["walks"][0]
    assert w["vertices"][0] == 0 and w["vertices"][-1] == 0 and w["length_m"] <= 15
    assert w["utility_nats"] > w["gain_nats"] > 0
    gj = json.loads((out / "plan.geojson").read_text())
    kinds = [f["properties"]["kind"] for f in gj["features"]]
    assert kinds.count("walk") == 1 and kinds.count("sample") == int(w["length_m"] / 0.5) + 1
    assert (out / "plan.png").stat().st_size > 10_000
    # score the planned walk: the same utility
    (tmp_path / "walk.json").write_text(json.dumps(w["vertices"]))
    assert main(args[:-2] + ["--score", str(tmp_path / "walk.json"), "--out",
                             str(tmp_path / "scored")]) == 0
    scored = json.loads((tmp_path / "scored" / "plan.json").read_text())
    assert scored["walks"][0]["gain_nats"] == pytest.approx(w["gain_nats"], rel=1e-9)
    # GA and greedy with a seed are deterministic; an earlier plan is replaced only when told
    ga = args[:-4] + ["--method", "ga", "--seed", "3", "--population", "20",
                      "--generations", "5", "--out", str(out)]
    assert main(ga) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    assert json.loads((out / "plan.json").read_text())["method"] == "exact"   # untouched
    assert main(ga + ["--overwrite"]) == 0
    first = json.loads((out / "plan.json").read_text())["walks"]
    assert main(ga + ["--overwrite"]) == 0
    assert json.loads((out / "plan.json").read_text())["walks"] == first


def test_cli_plan_survey_errors(tmp_path, capsys):
    _files(tmp_path)
    base = ["plan-survey", "--graph", str(tmp_path / "graph.json"), "--variance", "50",
            "--lengthscale", "8", "--noise", "10"]
    assert main(base + ["--budget", "2", "--start", "0", "--end", "11", "--out",
                        str(tmp_path / "a")]) == 2
    assert "below the shortest walk" in capsys.readouterr().err
    assert main(base + ["--budget", "20", "--start", "99", "--out", str(tmp_path / "b")]) == 2
    assert "no vertex with id" in capsys.readouterr().err
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "keep.txt").write_text("x")
    assert main(base + ["--budget", "20", "--out", str(foreign)]) == 2
    assert "not an earlier fpkit plan" in capsys.readouterr().err
    assert (foreign / "keep.txt").read_text() == "x"
    # an unreachable end
    g = {"nodes": [{"id": 0, "x_m": 0, "y_m": 0}, {"id": 1, "x_m": 1, "y_m": 0},
                   {"id": 2, "x_m": 9, "y_m": 9}], "edges": [[0, 1]]}
    (tmp_path / "g2.json").write_text(json.dumps(g))
    assert main(["plan-survey", "--graph", str(tmp_path / "g2.json"), "--budget", "50",
                 "--start", "0", "--end", "2", "--out", str(tmp_path / "c")]) == 2
    assert "not reachable" in capsys.readouterr().err
    # unreadable inputs name the file
    assert main(["plan-survey", "--graph", str(tmp_path / "none.json"), "--budget", "5",
                 "--out", str(tmp_path / "d")]) == 2
    assert "none.json: file not found" in capsys.readouterr().err
    (tmp_path / "walk.json").write_text("[0, 1")
    assert main(base + ["--score", str(tmp_path / "walk.json"), "--out",
                        str(tmp_path / "e")]) == 2
    assert "walk.json: not valid JSON" in capsys.readouterr().err
    # the request's own mistakes, refused before anything is loaded or written
    assert main(base + ["--out", str(tmp_path / "f")]) == 2
    assert "give --budget METRES (or --budgets B1,B2,... for several walkers)" \
        in capsys.readouterr().err
    assert main(base + ["--budget", "20", "--method", "greedy", "--walkers", "2", "--out",
                        str(tmp_path / "g")]) == 2
    assert "--method greedy plans one walker; for 2 walkers use ga or seq-ga" \
        in capsys.readouterr().err
    assert not (tmp_path / "f").exists() and not (tmp_path / "g").exists()


@pytest.mark.slow
def test_cli_plan_survey_on_a_dataset_floor(demo_dataset, tmp_path, capsys):
    ds, demo = demo_dataset.ds, demo_dataset.src
    out = tmp_path / "plan"
    assert main(["plan-survey", str(ds), "--building", "LIB", "--floor", "2", "--budget", "40",
                 "--spacing", "5", "--method", "greedy", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "fitted to" in text and "pilot fingerprints" in text
    gj = json.loads((out / "plan.geojson").read_text())
    lon, lat = gj["features"][0]["geometry"]["coordinates"][0]
    assert -81 < lon < -79 and 43 < lat < 44
    assert main(["plan-survey", str(ds), "--building", "LIB", "--floor", "9", "--budget", "40",
                 "--out", str(tmp_path / "x")]) == 2
    assert "has no floor 9" in capsys.readouterr().err
    assert main(["plan-survey", str(ds), "--building", "NOPE", "--floor", "1", "--budget",
                 "40", "--out", str(tmp_path / "y")]) == 2
    assert "unknown building 'NOPE'" in capsys.readouterr().err
    # the planned walk's GeoJSON scores back to the same utility
    planned = json.loads((out / "plan.json").read_text())["walks"][0]
    assert main(["plan-survey", str(ds), "--building", "LIB", "--floor", "2", "--spacing", "5",
                 "--score", str(out / "plan.geojson"), "--out", str(tmp_path / "rescore")]) == 0
    capsys.readouterr()
    again = json.loads((tmp_path / "rescore" / "plan.json").read_text())["walks"][0]
    assert again["vertices"] == planned["vertices"]
    assert again["gain_nats"] == pytest.approx(planned["gain_nats"], rel=1e-9)
    # a bare site file, no survey data yet: Table 6.1's kernel, no pilots
    assert main(["plan-survey", "--site", str(demo / "site.geojson"), "--building", "LIB",
                 "--floor", "2", "--spacing", "5", "--budget", "30", "--method", "greedy",
                 "--out", str(tmp_path / "bare")]) == 0
    text = capsys.readouterr().out
    assert "Table 6.1 defaults" in text and "0 pilot locations" in text
    # two walkers from two depots with different budgets
    assert main(["plan-survey", str(ds), "--building", "LIB", "--floor", "2", "--spacing", "5",
                 "--walkers", "2", "--budgets", "40,20", "--depots", "0,5", "--population",
                 "20", "--generations", "5", "--out", str(tmp_path / "two")]) == 0
    doc = json.loads((tmp_path / "two" / "plan.json").read_text())
    assert [w["walker"] for w in doc["walks"]] == [1, 2]
    assert doc["walks"][0]["length_m"] <= 40 and doc["walks"][1]["length_m"] <= 20


def _area_one() -> tuple[FloorGraph, np.ndarray]:
    """benchmarks/ipp.py's Area One: a 27-vertex grid with 2.5 m edges, 20 pilots (seed 1)."""
    blocked = {(2, 2), (2, 3), (0, 5)}
    pts = [(i, j) for j in range(6) for i in range(5) if (i, j) not in blocked]
    idx = {p: k for k, p in enumerate(pts)}
    edges = [(idx[(i, j)], idx[q]) for (i, j) in pts for q in ((i + 1, j), (i, j + 1))
             if q in idx]
    xy = 2.5 * np.array(pts, float)
    g = FloorGraph(list(range(len(pts))), xy, edges, [2.5] * len(edges))
    pilots = np.random.default_rng(1).uniform(xy.min(0), xy.max(0), (20, 2))
    return g, pilots


def test_greedy_is_algorithm_1_with_its_budget_plateau():
    """Alg. 1 stops at the first best vertex that does not fit, so its utility can stay the
    same as the budget grows (thesis Sec. 3.3.3.3: from 30 to 40 m on its Area One; here,
    with exact orders, from 30 to 37.5 m, then a step at 40); greedy-plus, which skips such
    vertices, keeps improving."""
    g, pilots = _area_one()
    u = PathUtility(g, gp.TABLE_6_1, pilot_xy=pilots)
    lit = [plan(SurveyProblem(g, 0, 0, b, u), "greedy") for b in (30, 35, 40)]
    plus = [plan(SurveyProblem(g, 0, 0, b, u), "greedy-plus") for b in (30, 35, 40)]
    assert lit[0].gain_nats == pytest.approx(lit[1].gain_nats)
    assert lit[2].gain_nats > lit[1].gain_nats + 1e-6
    assert plus[0].gain_nats < plus[1].gain_nats < plus[2].gain_nats
    assert all(q.gain_nats >= p.gain_nats - 1e-9 for p, q in zip(lit, plus))
    # every vertex of Alg. 1's walk was on it or added, and the walk fits its budget
    for p, b in zip(lit, (30, 35, 40)):
        assert p.walk[0] == p.walk[-1] == 0 and g.walk_length(p.walk) <= b + 1e-9


def test_ga_table_3_2_setting():
    t = GAParams.table_3_2(200)
    assert (t.population, t.generations, t.tournament, t.mutation_share) == (200, 5, 10, 0.9)
    with pytest.raises(ValueError, match="100 and 200"):
        GAParams.table_3_2(150)


@pytest.mark.slow
@pytest.mark.parametrize("start,end,budget", [(0, 0, 15.0), (0, 8, 12.5), (4, 4, 17.5)])
def test_exact_bound_is_never_below_the_optimum(start, end, budget):
    """Stopped early by its node limit, the exact planner's ``bound_nats`` is still at least
    the brute-force optimum (and its walk no better than it); once the search finishes, the
    bound equals the gain."""
    g = grid(3, 3)
    u = PathUtility(g, K, pilot_xy=np.array([[1.0, 4.0], [4.5, 0.5]]))
    pr = SurveyProblem(g, start, end, budget, u)
    best = float(max(u.gains(all_walks(g, start, {end}, budget))))
    stopped = 0
    for limit, memory, order in itertools.product((1, 2, 4, 8, 16, 32, 64, 10**6), (1, 2, 3),
                                                  ("best-first", "depth-first")):
        p = plan(pr, "exact", node_limit=limit, memory=memory, order=order)
        assert p.gain_nats <= best + 1e-9
        assert p.bound_nats >= best - 1e-9
        assert p.bound_nats >= p.gain_nats
        if p.optimal:
            assert p.bound_nats == pytest.approx(p.gain_nats, abs=1e-9)
            assert p.gap == 0.0
        else:
            stopped += 1
            assert "node limit" in p.message and p.gap > 0
    assert p.optimal and stopped >= 12


@pytest.mark.slow
def test_budget_sweep_equals_separate_runs_and_never_decreases():
    from fpkit.survey.sweep import plan_budgets
    g = grid(4, 3)
    u = PathUtility(g, K, pilot_xy=np.array([[3.0, 2.0]]))
    budgets = [5.0, 10.0, 15.0, 20.0, 25.0]
    sweep = plan_budgets(g, u, 0, 0, budgets, "exact")
    alone = [plan(SurveyProblem(g, 0, 0, B, PathUtility(g, K,
                                                         pilot_xy=np.array([[3.0, 2.0]]))),
                "exact") for B in budgets]
    assert all(p.optimal for p in sweep)
    for a, b in zip(sweep, alone):
        assert a.gain_nats == pytest.approx(b.gain_nats, rel=1e-9)
        assert a.bound_nats == pytest.approx(a.gain_nats, abs=1e-9)
    gains = [p.gain_nats for p in sweep]
    assert all(b > a for a, b in zip(gains, gains[1:]))
    # heuristics too: never below a smaller budget's walk (Alg. 1 on its own plateaus)
    for method in ("greedy", "greedy-plus", "ga"):
        kw = dict(population=30, generations=5) if method == "ga" else {}
        vals = [p.gain_nats for p in plan_budgets(g, u, 0, 11, [12.5, 15, 17.5, 20, 22.5],
                                                  method, **kw)]
        assert all(b >= a - 1e-12 for a, b in zip(vals, vals[1:])), method


def test_parse_budgets():
    from fpkit.survey.sweep import parse_budgets
    assert parse_budgets("120") == [120.0]
    assert parse_budgets("150,100, 150") == [100.0, 150.0]
    assert parse_budgets("20:100:20") == [20.0, 40.0, 60.0, 80.0, 100.0]
    assert parse_budgets("20:90:20") == [20.0, 40.0, 60.0, 80.0]
    for bad in ("abc", "20:10:5", "10:20:0", "1:2", "-5", ""):
        with pytest.raises(PlanError):
            parse_budgets(bad)


@pytest.mark.slow
def test_cli_plan_survey_budget_sweep(tmp_path, capsys):
    import pandas as pd
    gfile = tmp_path / "g.json"
    g = grid(4, 3)
    gfile.write_text(json.dumps(g.to_json()))
    out = tmp_path / "sweep"
    rc = main(["--quiet", "plan-survey", "--graph", str(gfile), "--variance", "50",
               "--lengthscale", "8", "--noise", "10", "--budget", "5:20:5", "--method",
               "exact", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "budget sweep (4 budgets" in text and "proved" in text
    curve = pd.read_parquet(out / "curve.parquet")
    assert list(curve["budget_m"]) == [5.0, 10.0, 15.0, 20.0]
    assert curve["gain_nats"].is_monotonic_increasing and curve["optimal"].all()
    assert np.allclose(curve["bound_nats"], curve["gain_nats"])
    doc = json.loads((out / "plan.json").read_text())
    assert [b["budget_m"] for b in doc["budgets"]] == [5.0, 10.0, 15.0, 20.0]
    assert doc["bound_nats"] == pytest.approx(doc["gain_nats"])
    gj = json.loads((out / "plan.geojson").read_text())
    assert sum(f["properties"]["kind"] == "budget_walk" for f in gj["features"]) == 4
    assert (out / "curve.png").stat().st_size > 0
    rc = main(["--quiet", "plan-survey", "--graph", str(gfile), "--variance", "50",
               "--lengthscale", "8", "--noise", "10", "--budget", "5:20", "--out",
               str(tmp_path / "bad")])
    assert rc != 0 and "START:STOP:STEP" in capsys.readouterr().err


@pytest.mark.slow
def test_recursive_greedy_keeps_the_constraints_and_is_no_better_than_exact():
    g = grid(4, 3)
    u = PathUtility(g, K, pilot_xy=np.array([[3.0, 2.0]]))
    for end, budget in ((0, 15.0), (11, 17.5)):
        pr = SurveyProblem(g, 0, end, budget, u)
        ex = plan(pr, "exact")
        r1, r2 = plan(pr, "rg", depth=1), plan(pr, "rg")
        for r in (r1, r2):
            check_walk(pr, r.walk)
            assert r.gain_nats <= ex.gain_nats + 1e-9
        # depth 2 searches a superset of depth 1's walks (three waypoints instead of one)
        assert r2.gain_nats >= r1.gain_nats - 1e-12
        # depth 1 is the best s -> u -> t of shortest paths: check it by enumeration
        best1 = max(u.gain(g.shortest(0, v) + g.shortest(v, end)[1:]) for v in range(g.n)
                    if g.dist[0, v] + g.dist[v, end] <= budget + 1e-9)
        assert r1.gain_nats == pytest.approx(best1, rel=1e-12)
    with pytest.raises(PlanError):
        plan(pr, "rg", depth=3)


@pytest.mark.slow
def test_local_search_only_improves_and_keeps_the_walk_feasible():
    from fpkit.survey.improve import improve_walk, iterated_local_search
    g = grid(5, 4)
    u = PathUtility(g, K, pilot_xy=np.array([[2.0, 2.0], [8.0, 6.0]]))
    pr = SurveyProblem(g, 0, 19, 30.0, u)
    start = g.shortest(0, 19)
    w, val = improve_walk(pr, start)
    check_walk(pr, w)
    assert val == pytest.approx(u.gain(w), rel=1e-12)
    assert val > u.gain(start) + 0.1          # the budget's room is used
    w2, val2 = iterated_local_search(pr, w, np.random.default_rng(0), rounds=5)
    check_walk(pr, w2)
    assert val2 >= val - 1e-12
    assert iterated_local_search(pr, w, np.random.default_rng(0), rounds=5) == (w2, val2)
    for share in (0.0, 1.0):        # ruins by cuts only, by detours only
        w3, val3 = iterated_local_search(pr, w, np.random.default_rng(1), rounds=8,
                                         detour_share=share)
        check_walk(pr, w3)
        assert val3 >= val - 1e-12 and val3 == pytest.approx(u.gain(w3), rel=1e-12)
    ex = plan(pr, "exact")
    assert val2 <= ex.gain_nats + 1e-9
    # GA's polish never loses what the generations found
    raw = plan(pr, "ga", seed=3, population=20, generations=3, polish=0, ils_rounds=0)
    pol = plan(pr, "ga", seed=3, population=20, generations=3)
    assert pol.gain_nats >= raw.gain_nats - 1e-12
    check_walk(pr, pol.walk)


def test_best_addition_is_the_largest_marginal_gain_of_every_addition():
    from fpkit.survey.improve import _additions, _best_addition
    g = grid(5, 4)
    u = PathUtility(g, K, pilot_xy=np.array([[2.0, 2.0], [8.0, 6.0]]))
    pr = SurveyProblem(g, 0, 19, 40.0, u)
    walk = g.shortest(0, 19)
    room = 40.0 - g.walk_length(walk)
    cands, at = _additions(pr, walk, room)
    assert len(cands) == len(at) > 20 and len(set(at)) > 3
    for c, x in zip(cands, at):
        check_walk(pr, c)
        assert x in walk and g.walk_length(c) <= 40.0 + 1e-9
    # brute force: the gain of each longer walk less the walk's own (the chain rule)
    brute = u.gains(cands) - u.gain(walk)
    dg, best = _best_addition(pr, walk, room)
    assert dg == pytest.approx(brute.max(), rel=1e-9)
    assert u.gain(best) - u.gain(walk) == pytest.approx(brute.max(), rel=1e-9)
    # the per-vertex blocks are the whole conditioned matrices' diagonal blocks
    base = u.walk_counts(walk)
    pts = np.arange(len(base))
    blocks = [np.array([0, 3, 7]), np.arange(20, 45), np.array([5])]
    C, Q = u.conditioned(base, pts)
    Cs, Qs = u.conditioned(base, pts, blocks=blocks)
    for b, Cb, Qb in zip(blocks, Cs, Qs):
        np.testing.assert_allclose(Cb, C[np.ix_(b, b)], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(Qb, Q[np.ix_(b, b)], rtol=1e-10, atol=1e-10)


def test_gain_changes_equal_rescoring_walks_that_drop_and_add_samples():
    from fpkit.survey.improve import _reroutes, _shortenings
    g = grid(5, 4)
    u = PathUtility(g, K, pilot_xy=np.array([[2.0, 2.0], [8.0, 6.0]]))
    pr = SurveyProblem(g, 0, 0, 60.0, u)
    # a walk with a U-turn, a detour and a revisited stretch, so every kind of change occurs
    walk = [0, 1] + g.shortest(0, 13) + g.shortest(13, 2)[1:] + g.shortest(2, 0)[1:]
    assert g.is_walk(walk)
    others = _shortenings(pr, walk) + _reroutes(pr, walk) + [g.shortest(0, 19), [0, 1, 0]]
    assert len(others) > 10
    base = u.walk_counts(walk)
    new = [u.walk_counts(w) for w in others]
    # some samples only removed, some only added, some both
    kinds = {(bool((c < base).any()), bool((c > base).any())) for c in new}
    assert {(True, False), (True, True)} <= kinds
    got = u.gain_changes(base, new)
    np.testing.assert_allclose(got, u.gains(others) - u.gain(walk), rtol=1e-9, atol=1e-10)
    # more samples never lose information; the walk itself changes nothing
    assert u.gain_changes(base, [base + 1, base])[0] > 0
    assert u.gain_changes(base, [base])[0] == 0.0
    assert u.gain_changes(base, []).shape == (0,)


def test_survey_field_judges_walks_by_localization_error():
    from fpkit.survey.evaluate import SurveyField, random_walk
    g = grid(5, 4)
    pil = np.random.default_rng(1).uniform([0, 0], [10, 7.5], (12, 2))
    f = SurveyField(g, pil, n_test=60, seed=0)
    rng = np.random.default_rng(0)
    w = random_walk(g, 0, 0, 25.0, rng)
    assert w[0] == 0 and w[-1] == 0 and g.walk_length(w) <= 25.0 + 1e-9 and g.is_walk(w)
    e0, e1 = f.errors([]), f.errors([w])
    assert e0.shape == e1.shape == (60,) and np.isfinite(e1).all()
    assert np.array_equal(e1, SurveyField(g, pil, n_test=60, seed=0).errors([w]))
    # the survey adds one fingerprint per sample point, with the radio's mean plus noise
    train = f.survey([w])
    n_samples = len(walk_samples(g, w, 0.5))
    assert len(train) == len(pil) + n_samples
    mean = f.mean_rss(walk_samples(g, w, 0.5))
    assert mean.shape == (n_samples, len(f._aps.bssid))
    # surveying a long walk over the area localizes better than the pilots alone
    long = random_walk(g, 0, 0, 120.0, np.random.default_rng(1))
    assert np.nanmean(f.errors([long])) < np.nanmean(e0)


@pytest.mark.slow
def test_exact_on_a_corridor_with_short_edges_equals_brute_force():
    """1 m edges, 2 samples each: the bound remembers several traversals (the default there);
    still exact, and its certificate never below the optimum."""
    xy = np.array([[float(x), 0.0] for x in range(6)] + [[2.0, -1.0], [2.0, -2.0]])
    edges = [(i, i + 1) for i in range(5)] + [(2, 6), (6, 7)]
    g = FloorGraph(list(range(len(xy))), xy, edges, [1.0] * len(edges))
    u = PathUtility(g, K, pilot_xy=np.array([[4.0, 0.5]]))
    from fpkit.survey.exact import _Search
    for end, budget in ((0, 8.0), (7, 7.0)):
        pr = SurveyProblem(g, 0, end, budget, u)
        assert _Search(pr, 10, 10).h > 1
        best = float(max(u.gains(all_walks(g, 0, {end}, budget))))
        p = plan(pr, "exact")
        assert p.optimal and p.gain_nats == pytest.approx(best, rel=1e-9)
        for limit in (1, 3, 10, 30):
            q = plan(pr, "exact", node_limit=limit)
            assert q.bound_nats >= best - 1e-9 and q.gain_nats <= best + 1e-9


def _node_bounds(pr, memory, keep_residual=True):
    """Every bound the exact search computes, with the walk it was computed for (no
    incumbent, no limits: a full search)."""
    from fpkit.survey.exact import _Search

    class Recording(_Search):
        def _dfs(self, walk, *a):
            self._walk = tuple(walk)
            return super()._dfs(walk, *a)

        def _bound(self, *a):
            b = super()._bound(*a)
            self.rec.append((self._walk, b))
            return b

        def _keep_residual(self, edges):
            if keep_residual:
                super()._keep_residual(edges)

    s = Recording(pr, 600, 10**7, memory)
    s.rec = []
    s.run()
    return s.rec


@pytest.mark.parametrize("start,end,budget,memory", [(0, 0, 15.0, 1), (0, 8, 12.5, 1),
                                                     (4, 4, 17.5, 1), (0, 0, 15.0, 2),
                                                     (4, 4, 15.0, 3)])
def test_exact_bound_at_every_node_is_above_every_continuation(start, end, budget, memory):
    """The bound the search prunes with, at every node it computes one for, is at least the
    best gain of any walk that continues that node's walk (brute force), and keeping the
    residual blocks makes it tighter than the white-noise surrogate alone."""
    g = grid(3, 3)
    u = PathUtility(g, K, pilot_xy=np.array([[1.0, 4.0], [4.5, 0.5]]))
    pr = SurveyProblem(g, start, end, budget, u)
    walks = all_walks(g, start, {end}, budget)
    gains = u.gains(walks)
    tight = _node_bounds(pr, memory)
    loose = dict(_node_bounds(pr, memory, keep_residual=False))
    assert len(tight) > 10
    tighter = 0
    for prefix, b in tight:
        n = len(prefix)
        best = max(float(x) for w, x in zip(walks, gains) if tuple(w[:n]) == prefix)
        assert b >= best - 1e-9, (prefix, b, best)
        if prefix in loose:
            assert b <= loose[prefix] + 1e-9
            tighter += b < loose[prefix] - 1e-3
    assert tighter >= len(tight) // 2


def test_residual_blocks_keep_the_rest_positive_semidefinite():
    """``Q - blockdiag(B_e) >= 0`` for the optimised blocks and for the one-``beta`` fallback,
    and the optimised ones keep more."""
    from fpkit.survey.exact import residual_blocks
    g = grid(4, 3)
    u = PathUtility(g, K, pilot_xy=np.array([[3.0, 2.0]]))
    interior = np.stack(u.edge_interior)
    Q = u.C_VD
    kept = []
    for max_points in (10**6, 1):
        V, lam = residual_blocks(Q, interior, max_points=max_points)
        B = np.zeros_like(Q)
        for e, ix in enumerate(interior):
            B[np.ix_(ix, ix)] = V[e] @ np.diag(lam[e]) @ V[e].T
            # each block is a share (0, 1) of the residual's own block
            share = lam[e] / np.linalg.eigvalsh(Q[np.ix_(ix, ix)])
            assert np.all(share > 0) and np.all(share < 1) and np.ptp(share) < 1e-6
        assert np.linalg.eigvalsh(Q - B).min() >= -1e-9 * np.abs(Q).max()
        kept.append(lam.sum())
    assert kept[0] > 1.05 * kept[1]


def test_exact_starts_from_ga_on_every_budget_and_refuses_bad_options(monkeypatch):
    """By default the exact search runs GA first, on every budget, and still proves the
    brute-force optimum; ``ga_first=False`` skips it; an unknown order is refused by name."""
    import fpkit.survey.planners as planners
    g = grid(3, 3)
    u = PathUtility(g, K, pilot_xy=np.array([[1.0, 4.0], [4.5, 0.5]]))
    pr = SurveyProblem(g, 0, 0, 15.0, u)
    best = float(max(u.gains(all_walks(g, 0, {0}, 15.0))))
    calls = []
    real_ga = planners.ga

    def counting_ga(*a, **k):
        calls.append(1)
        return real_ga(*a, **k)

    monkeypatch.setattr(planners, "ga", counting_ga)
    p = plan(pr, "exact")
    assert calls and p.optimal and p.gain_nats == pytest.approx(best, rel=1e-9)
    calls.clear()
    plan(pr, "exact", ga_first=False)
    assert not calls
    with pytest.raises(PlanError, match="order"):
        plan(pr, "exact", order="breadth-first")


def test_every_registered_planner_runs_through_one_signature(monkeypatch):
    """fpkit.survey.methods.PLANNERS is the one place planners are named: each one-walker
    planner runs by name with (problem, seed, progress, options) and returns a valid walk; a
    planner added to the table is reachable by plan()."""
    from fpkit.survey import methods
    from fpkit.survey.problem import Plan
    g = grid(3, 3)
    u = PathUtility(g, K, pilot_xy=np.array([[1.0, 4.0]]))
    pr = SurveyProblem(g, 0, 0, 12.5, u)
    for name in methods.METHODS:
        p = plan(pr, name, seed=1, progress=False)
        assert isinstance(p, Plan) and p.gain_nats > 0
        check_walk(pr, p.walk)
    assert set(methods.WALKER_METHODS) == {"seq-ga", "joint-ga"}

    def straight(problem, *, seed=0, progress=False):
        w = problem.graph.shortest(problem.start, problem.ends[0])
        gain = problem.utility.gain(w)
        return Plan("straight", [w], problem.utility.base_nats + gain, gain,
                    [problem.graph.walk_length(w)], 0.0)

    monkeypatch.setitem(methods.PLANNERS, "straight",
                        methods.PlannerSpec("straight", f"{__name__}:_STRAIGHT"))
    monkeypatch.setitem(globals(), "_STRAIGHT", straight)
    assert plan(pr, "straight").walk == [0]
    with pytest.raises(PlanError, match="unknown method 'annealing'"):
        plan(pr, "annealing")


def test_survey_request_checks_itself_before_any_floor(tmp_path):
    """The request's own mistakes are named before a floor, graph or pilot file is read (the
    dataset here does not exist)."""
    from fpkit.errors import SurveyError
    from fpkit.survey.request import SurveyRequest
    from fpkit.survey.run import plan_survey
    missing = tmp_path / "no-such-dataset"
    cases = [(SurveyRequest(dataset=missing), "give --budget"),
             (SurveyRequest(dataset=missing, budget_m="abc"), "budget"),
             (SurveyRequest(dataset=missing, budget_m=50, method="annealing"), "annealing"),
             (SurveyRequest(dataset=missing, budget_m="20:60:20", walkers=2), "one walker")]
    for req, words in cases:
        with pytest.raises(SurveyError, match=words):
            plan_survey(req)
    req = SurveyRequest(budget_m="20:60:20", method="exact")
    assert req.check() == ([20.0, 40.0, 60.0], "exact", True)
    assert req.replace(building="B", floor=2).floor == 2 and req.floor is None

"""HOCBF-HJ's vertex enumeration against a brute-force dense search over both controls."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from loganalytics.reach.hocbf_game import constrained_game, cut_box_max, cut_box_values

game = jax.jit(jax.vmap(constrained_game))


def _line_points(w, rhs, lo, hi, n):
    """Dense points of {u in box : w.u = rhs}, by sweeping each coordinate and solving for the other."""
    pts = []
    for i in (0, 1):
        j = 1 - i
        if abs(w[j]) < 1e-12:
            continue
        ui = np.linspace(lo[i], hi[i], n)
        uj = (rhs - w[i] * ui) / w[j]
        p = np.empty((n, 2))
        p[:, i], p[:, j] = ui, uj
        pts.append(p[(uj >= lo[j] - 1e-9) & (uj <= hi[j] + 1e-9)])
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def _box_points(lo, hi, n_in, n_edge):
    g = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], n_in), np.linspace(lo[1], hi[1], n_in)), -1).reshape(-1, 2)
    t = np.linspace(0, 1, n_edge)
    edges = [np.stack([lo[0] + t * (hi[0] - lo[0]), np.full_like(t, y)], -1) for y in (lo[1], hi[1])]
    edges += [np.stack([np.full_like(t, x), lo[1] + t * (hi[1] - lo[1])], -1) for x in (lo[0], hi[0])]
    return np.concatenate([g] + edges)


def _dense_inner(q, lo, hi, w, r, pts, n_line=400):
    """max q.u over dense samples of {box, w.u + r >= 0}, one value per offset r (K,): the fixed
    samples ``pts`` plus a sweep of the cut line w.u = -r (where the LP optimum usually lies)."""
    best = np.where(pts @ w + r[:, None] >= 0, (pts @ q)[None, :], -np.inf).max(axis=1)
    for i in (0, 1):
        j = 1 - i
        if abs(w[j]) < 1e-12:
            continue
        ui = np.linspace(lo[i], hi[i], n_line)[None, :]
        uj = (-r[:, None] - w[i] * ui) / w[j]
        ok = (uj >= lo[j] - 1e-9) & (uj <= hi[j] + 1e-9)
        best = np.maximum(best, np.where(ok, q[i] * ui + q[j] * uj, -np.inf).max(axis=1))
    return best


def _random_problem(rng):
    def box():
        lo = -rng.uniform(0.1, 2.0, 2)
        hi = rng.uniform(0.1, 2.0, 2)
        if rng.random() < 0.25:  # a saturated accel axis: [0, hi] or [lo, 0]
            (lo if rng.random() < 0.5 else hi)[1] = 0.0
        return lo, hi

    (lo_a, hi_a), (lo_b, hi_b) = box(), box()
    q_a, q_b, G, H = (rng.normal(size=2) for _ in range(4))
    c = rng.normal() * 2.0
    return q_a, q_b, lo_a, hi_a, lo_b, hi_b, G, H, c


def _brute_force(q_a, q_b, lo_a, hi_a, lo_b, hi_b, G, H, c):
    g_max = np.where(G >= 0, hi_a, lo_a) @ G
    pts_a = _box_points(lo_a, hi_a, 21, 200)
    pts_b = _box_points(lo_b, hi_b, 21, 200)
    pts_b = np.concatenate([pts_b, _line_points(H, -(c + g_max), lo_b, hi_b, 200)])
    pts_b = pts_b[pts_b @ H + c + g_max >= -1e-9]
    if len(pts_b) == 0:
        return None
    inner = _dense_inner(q_a, lo_a, hi_a, G, c + pts_b @ H, pts_a)
    return float(np.min(inner + pts_b @ q_b))


def test_vertex_enumeration_matches_dense_search():
    rng = np.random.default_rng(0)
    problems = [_random_problem(rng) for _ in range(60)]
    args = [np.array([p[i] for p in problems], np.float32) for i in range(9)]
    value, u_a, u_b, empty = (np.asarray(x) for x in game(*args[:2], (args[2], args[3]), (args[4], args[5]), *args[6:]))
    n_checked = 0
    for k, p in enumerate(problems):
        dense = _brute_force(*[np.asarray(x, np.float64) for x in p])
        q_a, q_b, lo_a, hi_a, lo_b, hi_b, G, H, c = p
        if dense is None:  # U~_B empty: the WC fallback
            assert empty[k]
            wc = np.where(q_a >= 0, hi_a, lo_a) @ q_a + np.where(q_b > 0, lo_b, hi_b) @ q_b
            assert value[k] == pytest.approx(wc, abs=1e-5)
            continue
        n_checked += 1
        assert not empty[k]
        scale = np.abs(q_a) @ (hi_a - lo_a) + np.abs(q_b) @ (hi_b - lo_b)
        # The dense search samples the polygons at spacing ~ width/200 (edges and cut lines).
        assert value[k] == pytest.approx(dense, abs=0.01 * scale), k
        # The reported controls are feasible and attain the value.
        assert np.all(u_b[k] >= lo_b - 1e-5) and np.all(u_b[k] <= hi_b + 1e-5)
        assert np.all(u_a[k] >= lo_a - 1e-5) and np.all(u_a[k] <= hi_a + 1e-5)
        assert G @ u_a[k] + H @ u_b[k] + c >= -1e-4 * (1 + abs(c))
        assert q_a @ u_a[k] + q_b @ u_b[k] == pytest.approx(value[k], abs=1e-4 * (1 + scale))
    assert n_checked >= 30


def test_cut_box_max_matches_dense_search():
    rng = np.random.default_rng(1)
    for _ in range(40):
        q, w = rng.normal(size=2), rng.normal(size=2)
        lo, hi = -rng.uniform(0.1, 2, 2), rng.uniform(0.1, 2, 2)
        g_max = np.where(w >= 0, hi, lo) @ w
        r = np.array([-g_max + rng.uniform(0, 2 * abs(g_max) + 0.1) for _ in range(5)])
        value, u = (np.asarray(x)
                    for x in jax.jit(cut_box_max)(*(jnp.asarray(x, jnp.float32) for x in (q, lo, hi, w, r))))
        dense = _dense_inner(q, lo, hi, w, r, _box_points(lo, hi, 41, 400))
        np.testing.assert_allclose(value, dense, atol=0.01 * np.abs(q) @ (hi - lo))
        assert np.all(u @ w + r >= -1e-4)
        closed = np.asarray(jax.jit(lambda *a: jnp.stack(cut_box_values(*a[:4], list(a[4]))))(
            *(jnp.asarray(x, jnp.float32) for x in (q, lo, hi, w, r))))
        np.testing.assert_allclose(closed, value, rtol=1e-5, atol=1e-5)  # the solver's value-only form


def test_solver_hamiltonian_with_precomputed_terms_equals_the_reference_game():
    """What the solver runs (state-only terms hoisted, 12 per node) gives the reference enumeration's H,
    including the states where U~_B is empty (WC-HJ fallback) and the saturated speeds."""
    from loganalytics import reach
    from loganalytics.spec import ConceptSpec

    # the physical chart: the reference game works on physical states (the chart map has its own test)
    hg = reach.make_game("hocbf-hj", ConceptSpec(), {"family": "linear", "alpha1": [2.0], "alpha2": [2.0]},
                         chart="physical")
    lo, hi = (np.array(b) for b in reach.grids.PHYSICAL_DOMAIN)
    rng = np.random.default_rng(11)
    states = rng.uniform(lo, hi, (4000, 6))
    states[:200, 3] = hi[3]  # ego at the speed limit
    states[200:400, 5] = lo[5]  # contender stopped
    s = jnp.asarray(states, jnp.float32)
    p = jnp.asarray(rng.normal(size=(4000, 6)), jnp.float32)
    aug = jnp.concatenate([s, jax.jit(jax.vmap(hg.state_terms))(s)], -1)
    assert aug.shape[1] == 6 + hg.N_STATE_TERMS
    fast = jax.jit(jax.vmap(lambda x, q: hg.hamiltonian(x, 0.0, 0.0, q)))(aug, p)
    ref = jax.jit(jax.vmap(lambda x, q: hg.solve_game(x, q)[0]))(s, p)
    empty = jax.jit(jax.vmap(hg.fallback))(s)
    assert 0 < int(empty.sum()) < len(states)  # both branches are exercised
    np.testing.assert_allclose(np.asarray(fast), np.asarray(ref), rtol=1e-5, atol=1e-5)

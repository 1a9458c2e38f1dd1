"""Exact Brake and Constant (loganalytics.reach.closed_form) against independent references: brute-force
time sampling and numpy polynomial roots (tests/_closed_form_oracles.py), hand-solved special cases,
and properties the exact minimum must have (V <= l, monotone in T, the semigroup relation, symmetries)."""

import math

import numba
import numpy as np
import pytest

from _closed_form_oracles import adversarial_states, l_at, polynomial_min_l, sampled_min_l, travel
from loganalytics.reach import closed_form as cf
from loganalytics.spec import ConceptSpec

SPEC = ConceptSpec()
SPEC_VMIN = ConceptSpec(speed_range=(4.0, 45.0))  # a car at or below 4 m/s rolls on: the third Brake piece
A, B = SPEC.ellipse
CONCEPTS = ("brake", "constant")
# The relative agreement asserted against the brute-force references (measured: ~6e-15, docs/closed_forms.md).
RTOL = 1e-10


def uniform_states(rng, n):
    lo = np.array([-20, -8, -np.pi, 0, -np.pi, 0])
    hi = np.array([20, 8, np.pi, 35, np.pi, 35])
    return rng.uniform(lo, hi, (n, 6))


def rel_err(ours, ref):
    return np.abs(ours - ref) / np.maximum(1.0, np.abs(ref))


# --------------------------------------------------------------------------- against brute force
@pytest.mark.parametrize("spec", [SPEC, SPEC_VMIN], ids=["v_min=0", "v_min=4"])
@pytest.mark.parametrize("concept", CONCEPTS)
def test_matches_dense_time_sampling(concept, spec):
    rng = np.random.default_rng(0)
    groups = adversarial_states(rng, 120, spec) | {"uniform": uniform_states(rng, 800)}
    for name, states in groups.items():
        ours = cf.closed_form_value(concept, states, spec)
        ref = sampled_min_l(states, spec, concept == "brake", n_times=2001)
        assert rel_err(ours, ref).max() <= RTOL, name
        # every candidate is a point of the trajectory: never meaningfully above the sampled minimum
        assert np.all(ours <= ref + 1e-12 * np.maximum(1.0, np.abs(ref))), name


@pytest.mark.parametrize("spec", [SPEC, SPEC_VMIN], ids=["v_min=0", "v_min=4"])
def test_brake_matches_polynomial_roots(spec):
    rng = np.random.default_rng(1)
    groups = adversarial_states(rng, 60, spec) | {"uniform": uniform_states(rng, 300)}
    for name, states in groups.items():
        ours = cf.brake_value(states, spec)
        assert rel_err(ours, polynomial_min_l(states, spec, brake=True)).max() <= RTOL, name


@pytest.mark.slow
def test_large_seeded_sweep_against_both_references():
    """The figures of docs/closed_forms.md: ``pytest -m slow -s tests/test_reach_closed_form.py``."""
    for spec in (SPEC, SPEC_VMIN):
        rng = np.random.default_rng(2026)
        groups = adversarial_states(rng, 4000, spec) | {"uniform": uniform_states(rng, 40000)}
        states = np.concatenate(list(groups.values()))
        for concept in CONCEPTS:
            ours = cf.closed_form_value(concept, states, spec)
            sampled = rel_err(ours, sampled_min_l(states, spec, concept == "brake", n_times=20001))
            poly = rel_err(ours[::5], polynomial_min_l(states[::5], spec, concept == "brake"))
            print(f"v_min={spec.speed_range[0]:g} {concept}: {len(states):,} states, max rel. diff vs sampling "
                  f"{sampled.max():.2e} (mean {sampled.mean():.1e}), "
                  f"vs polynomial roots ({len(poly):,}) {poly.max():.2e}")
            assert sampled.max() <= RTOL and poly.max() <= RTOL


def test_references_see_a_dropped_cubic_term():
    """Minimize with the cubic term of dl/dt dropped and no Newton step (the quadratic's raw roots, in
    numpy) on near-parallel braking pairs: the references see errors far above RTOL."""
    rng = np.random.default_rng(3)
    s = uniform_states(rng, 3000)
    s[:, 4] = s[:, 2] + rng.normal(0, 0.02, len(s))  # small relative headings: a small cubic term
    s[:, [3, 5]] = rng.uniform(SPEC.brake_decel * SPEC.horizon, 35, (len(s), 2))  # braking all along [0, T]
    ref = sampled_min_l(s, SPEC, True, n_times=2001)
    dx, dy, th_a, v_a, th_b, v_b = s.T
    T, h = SPEC.horizon, -0.5 * SPEC.brake_decel
    q = np.stack([dx / A, dy / B])
    w = np.stack([(v_b * np.cos(th_b) - v_a * np.cos(th_a)) / A, (v_b * np.sin(th_b) - v_a * np.sin(th_a)) / B])
    hh = np.stack([h * (np.cos(th_b) - np.cos(th_a)) / A, h * (np.sin(th_b) - np.sin(th_a)) / B])
    c2, c1, c0 = 3 * (w * hh).sum(0) * T**2, ((w * w).sum(0) + 2 * (q * hh).sum(0)) * T, (q * w).sum(0)
    roots = np.stack([(-c1 + sign * np.sqrt(np.maximum(c1**2 - 4 * c2 * c0, 0))) / (2 * c2) for sign in (-1, 1)])
    z = np.concatenate([np.zeros((1, len(s))), np.ones((1, len(s))), np.clip(np.nan_to_num(roots), 0, 1)])
    rough = np.min([((q + w * T * zi + hh * (T * zi) ** 2) ** 2).sum(0) for zi in z], axis=0) - 1
    print(f"cubic term dropped, no polish: max rel. error {rel_err(rough, ref).max():.1e}; "
          f"closed form: {rel_err(cf.brake_value(s, SPEC), ref).max():.1e}")
    assert rel_err(rough, ref).max() > 1e3 * RTOL
    assert rel_err(cf.brake_value(s, SPEC), ref).max() <= RTOL


# --------------------------------------------------------------------------- the cubic alone
def random_cubics(rng, n):
    """(n, 4) coefficients c3 >= 0, c2, c1, c0 of mixed magnitudes (1e-9 .. 1e2), a tenth with c3 = 0,
    a tenth with c3 = c2 = 0, and double and triple roots inside [0, 1]."""
    c = rng.choice([-1, 1], (n, 4)) * 10.0 ** rng.uniform(-9, 2, (n, 4))
    c[:, 0] = np.abs(c[:, 0])
    c[: n // 10, 0] = 0.0
    c[n // 10: n // 5, :2] = 0.0
    r, k = rng.uniform(0, 1, (n // 10, 2)), slice(n // 5, n // 5 + n // 10)  # c3 (z - r0)^2 (z - r1)
    c[k] = np.stack([np.ones(n // 10), -(2 * r[:, 0] + r[:, 1]), r[:, 0] ** 2 + 2 * r[:, 0] * r[:, 1],
                     -r[:, 0] ** 2 * r[:, 1]], 1)
    c[k.stop: k.stop + 20] = [1.0, -1.5, 0.75, -0.125]  # (z - 1/2)^3
    return c


def quartic(c, z):
    """The antiderivative of the cubic: its minima over [0, 1] are what the candidates must find."""
    return ((c[0] / 4 * z + c[1] / 3) * z + c[2] / 2) * z * z + c[3] * z


def test_cubic_candidates_find_the_quartic_minimum():
    rng = np.random.default_rng(13)
    worst = 0.0
    for c in random_cubics(rng, 4000):
        roots = np.roots(c) if np.any(c != 0) else np.array([])
        real = roots.real[np.abs(roots.imag) <= 1e-6 * (1 + np.abs(roots))]
        ref = min(quartic(c, z) for z in [0.0, 1.0, *np.clip(real, 0, 1)])
        scale = np.abs(c).sum()
        ends = min(quartic(c, 0.0), quartic(c, 1.0))
        if cf._may_have_interior_min(*c):
            z0, z1 = cf.cubic_min_candidates(*c)
            got = min(ends, quartic(c, np.clip(z0, 0, 1)), quartic(c, np.clip(z1, 0, 1)))
        else:  # excluded: the minimum must be at an end
            got = ends
        assert got - ref <= 1e-12 * scale, c
        worst = max(worst, (got - ref) / scale)
    print(f"4,000 random cubics: candidates' quartic minimum above the numpy-roots one by at most {worst:.1e} "
          "of the coefficient scale")


# --------------------------------------------------------------------------- exact special cases
def row(dx, dy, th_a, v_a, th_b, v_b):
    return np.array([[dx, dy, th_a, v_a, th_b, v_b]], np.float64)


@pytest.mark.parametrize("concept", CONCEPTS)
def test_rigid_pair_keeps_its_initial_value(concept):
    """Same heading and speed (both braking alike, or both cruising): the gap never changes, V = l(s)."""
    rng = np.random.default_rng(4)
    s = uniform_states(rng, 500)
    s[:, 4], s[:, 5] = s[:, 2], s[:, 3]
    l0 = (s[:, 0] / A) ** 2 + (s[:, 1] / B) ** 2 - 1
    np.testing.assert_allclose(cf.closed_form_value(concept, s, SPEC), l0, rtol=0, atol=1e-12)


def test_head_on_by_hand():
    """A at 20 m/s, B at 15 m/s toward it, 60 m apart in one lane (dy = 0.6 m)."""
    d, dy, va, vb = 60.0, 0.6, 20.0, 15.0
    s = row(d, dy, 0.0, va, math.pi, vb)
    # Constant: the gap closes at 35 m/s and is 60 - 70 = -10 m at T = 2 s, so the centres pass: dx = 0.
    assert cf.constant_value(s, SPEC)[0] == pytest.approx((dy / B) ** 2 - 1, abs=1e-12)
    # Brake: A covers 20*2 - 3*4 = 28 m, B stops after 2.5 s > T and covers 30 - 12 = 18 m: gap 14 m at T.
    assert cf.brake_value(s, SPEC)[0] == pytest.approx((14.0 / A) ** 2 + (dy / B) ** 2 - 1, abs=1e-12)
    # 40 m apart: the braking gap closes at 40 - 28 - 18 < 0 before T; dx = 0 at the root of 40 = 35 t - 6 t^2.
    s = row(40.0, dy, 0.0, va, math.pi, vb)
    t_hit = (35 - math.sqrt(35**2 - 4 * 6 * 40)) / (2 * 6)
    assert 0 < t_hit < SPEC.horizon
    assert cf.brake_value(s, SPEC)[0] == pytest.approx((dy / B) ** 2 - 1, abs=1e-12)


def test_head_on_brake_to_a_stop_by_hand():
    """Both stop within T (speeds 6 and 9 m/s stop after 1 s and 1.5 s, covering 3 m and 6.75 m):
    the closest approach is the final gap."""
    s = row(15.0, 0.0, 0.0, 6.0, math.pi, 9.0)
    assert cf.brake_value(s, SPEC)[0] == pytest.approx(((15 - 3 - 6.75) / A) ** 2 - 1, abs=1e-12)
    # v_min = 4: A brakes 1/3 s (1.667 m) then rolls at 4 m/s, B brakes 5/6 s (5.417 m) then rolls: 18.42 m
    # covered by T, more than the 15 m gap (they meet: V = -1 in one lane), less than a 25 m gap
    ta, tb = 2 / 6, 5 / 6
    covered = (6 * ta - 3 * ta**2 + 4 * (2 - ta)) + (9 * tb - 3 * tb**2 + 4 * (2 - tb))
    assert cf.brake_value(s, SPEC_VMIN)[0] == pytest.approx(-1.0, abs=1e-12)
    s[0, 0] = 25.0
    assert cf.brake_value(s, SPEC_VMIN)[0] == pytest.approx(((25 - covered) / A) ** 2 - 1, abs=1e-12)


def test_crossing_and_tangential_pass_by_hand():
    # A stopped; B crosses 2 m ahead of it, from 10 m to its right, at 8 m/s (reaches dy = 0 at 1.25 s)
    s = row(2.0, -10.0, 0.0, 0.0, math.pi / 2, 8.0)
    assert cf.constant_value(s, SPEC)[0] == pytest.approx((2.0 / A) ** 2 - 1, abs=1e-12)
    # B overtakes at a lateral offset of exactly b: it touches the ellipse, V = 0
    s = row(-10.0, B, 0.0, 20.0, 0.0, 30.0)
    assert cf.constant_value(s, SPEC)[0] == pytest.approx(0.0, abs=1e-12)
    assert cf.brake_value(s, SPEC)[0] == pytest.approx(0.0, abs=1e-12)  # equal decelerations cancel


@pytest.mark.parametrize("v_min", [0.0, 4.0])
def test_brake_equals_constant_where_the_braking_cancels(v_min):
    """Equal headings and neither car stops within T: the decelerations cancel and Brake is Constant.
    Both cars at or below v_min: neither brakes, and Brake is Constant again."""
    spec = ConceptSpec(speed_range=(v_min, 45.0))
    rng = np.random.default_rng(5)
    s = uniform_states(rng, 500)
    s[:, 4] = s[:, 2]
    s[:, [3, 5]] = rng.uniform(v_min + spec.brake_decel * spec.horizon, 40, (500, 2))
    np.testing.assert_allclose(cf.brake_value(s, spec), cf.constant_value(s, spec), rtol=0, atol=1e-11)
    if v_min > 0:
        s = uniform_states(rng, 500)
        s[:, [3, 5]] = rng.uniform(0, v_min, (500, 2))
        np.testing.assert_allclose(cf.brake_value(s, spec), cf.constant_value(s, spec), rtol=0, atol=1e-11)


# --------------------------------------------------------------------------- properties
@pytest.mark.parametrize("concept", CONCEPTS)
def test_value_is_at_most_l_and_non_increasing_in_the_horizon(concept):
    rng = np.random.default_rng(6)
    s = uniform_states(rng, 2000)
    l0 = (s[:, 0] / A) ** 2 + (s[:, 1] / B) ** 2 - 1
    prev = l0 + 1e-12
    for horizon in (1e-9, 0.3, 1.0, 1.7, 2.0, 3.5, 6.0):
        v = cf.closed_form_value(concept, s, SPEC_VMIN.replace(horizon=horizon))
        assert np.all(v <= prev + 1e-12)
        prev = v
    assert 0.2 < np.mean(prev < l0 - 1e-6) < 0.99  # many states close in, others never do


def advance(s, t0, spec, brake):
    """The state at time t0 along the concept's trajectory (independent of the kernels)."""
    d, v_min = spec.brake_decel, spec.speed_range[0]
    dx, dy, th_a, v_a, th_b, v_b = s.T
    if brake:
        s_a, s_b = travel(v_a, t0, d, v_min), travel(v_b, t0, d, v_min)
        v_a, v_b = (np.where(v <= v_min, v, np.maximum(v - d * t0, v_min)) for v in (v_a, v_b))
    else:
        s_a, s_b = s[:, 3] * t0, s[:, 5] * t0
    return np.stack([dx + s_b * np.cos(th_b) - s_a * np.cos(th_a), dy + s_b * np.sin(th_b) - s_a * np.sin(th_a),
                     th_a, v_a, th_b, v_b], axis=1)


@pytest.mark.parametrize("concept", CONCEPTS)
def test_semigroup_relation(concept):
    """V_T(s) = min(V_t0(s), V_{T - t0}(s(t0))): the minimum over [0, T] splits at any t0."""
    rng = np.random.default_rng(7)
    s = np.concatenate([uniform_states(rng, 1500), *adversarial_states(rng, 100, SPEC_VMIN).values()])
    T = SPEC_VMIN.horizon
    whole = cf.closed_form_value(concept, s, SPEC_VMIN)
    for t0 in (0.37, 1.0, 1.6):
        first = cf.closed_form_value(concept, s, SPEC_VMIN.replace(horizon=t0))
        rest = cf.closed_form_value(concept, advance(s, t0, SPEC_VMIN, concept == "brake"),
                                    SPEC_VMIN.replace(horizon=T - t0))
        assert rel_err(whole, np.minimum(first, rest)).max() <= RTOL


@pytest.mark.parametrize("concept", CONCEPTS)
def test_symmetries(concept):
    """Swapping ego and contender, and mirroring the road in x or y, leave V unchanged."""
    rng = np.random.default_rng(8)
    s = uniform_states(rng, 2000)
    v = cf.closed_form_value(concept, s, SPEC_VMIN)
    dx, dy, th_a, v_a, th_b, v_b = s.T
    for image in (np.stack([-dx, -dy, th_b, v_b, th_a, v_a], 1), np.stack([dx, -dy, -th_a, v_a, -th_b, v_b], 1),
                  np.stack([-dx, dy, np.pi - th_a, v_a, np.pi - th_b, v_b], 1)):
        assert rel_err(cf.closed_form_value(concept, image, SPEC_VMIN), v).max() <= RTOL


# --------------------------------------------------------------------------- API and layouts
def test_rows_columns_and_scalar_functions_agree():
    rng = np.random.default_rng(9)
    s = uniform_states(rng, 3000)
    s[::50] = np.nan
    s[7, 3], s[8, 0] = np.inf, -np.inf
    brake, constant = cf.closed_form_rows(s, SPEC_VMIN)
    cols = np.ascontiguousarray(s.T)
    b2, c2 = cf.closed_form_columns(cols, SPEC_VMIN)
    np.testing.assert_array_equal(b2, brake)
    np.testing.assert_array_equal(c2, constant)
    np.testing.assert_array_equal(cf.brake_value(s, SPEC_VMIN), brake)
    np.testing.assert_array_equal(cf.constant_value(s, SPEC_VMIN), constant)
    bad = ~np.all(np.isfinite(s), axis=1)
    assert np.isnan(brake[bad]).all() and np.isnan(constant[bad]).all() and np.isfinite(brake[~bad]).all()

    params = cf.kernel_params(SPEC_VMIN)
    got = scalar_caller(cols, *params)
    for k, want in enumerate((brake, constant, brake, constant)):
        np.testing.assert_array_equal(got[k], want)
    # fill_range over uneven ranges (a caller's own chunks), rows and columns
    for states, by_rows in ((cols, False), (np.ascontiguousarray(s), True)):
        out_b, out_c = np.full(len(s), 7.0), np.full(len(s), 7.0)
        for first, stop in ((0, 1), (1, 700), (700, 701), (701, 3000)):
            cf.fill_range(states, by_rows, first, stop, *params, out_b, out_c)
        np.testing.assert_array_equal(out_b, brake)
        np.testing.assert_array_equal(out_c, constant)


@numba.njit  # not cache=True: numba's cache would not see a change in the inlined closed_form functions
def scalar_caller(columns, a, b, decel, v_min, horizon):
    """The integration contract: the scalar functions called inside another numba kernel's loop."""
    n = columns.shape[1]
    out = np.empty((4, n))
    for k in range(n):
        dx, dy, th_a, v_a, th_b, v_b = columns[0, k], columns[1, k], columns[2, k], columns[3, k], columns[4, k], \
            columns[5, k]
        out[0, k] = cf.brake_min_l(dx, dy, th_a, v_a, th_b, v_b, a, b, decel, v_min, horizon)
        out[1, k] = cf.constant_min_l(dx, dy, th_a, v_a, th_b, v_b, a, b, horizon)
        out[2, k], out[3, k] = cf.fixed_control_min_l(dx, dy, th_a, v_a, th_b, v_b, a, b, decel, v_min, horizon)
    return out


def test_columns_are_read_in_place():
    """The pair extraction's block (rows 0-5 of an (8, M) float64 array) goes to the kernel uncopied."""
    rng = np.random.default_rng(10)
    floats = np.ascontiguousarray(np.concatenate([uniform_states(rng, 1000).T, rng.normal(size=(2, 1000))]))
    block = floats[:6]
    assert cf._as_block(block, 0, "(6, N)") is block
    np.testing.assert_array_equal(cf.closed_form_columns(block)[0], cf.brake_value(block.T))


def test_dtypes_strides_and_bad_input():
    rng = np.random.default_rng(11)
    s = uniform_states(rng, 200)
    ref = cf.brake_value(s)
    np.testing.assert_array_equal(cf.brake_value(np.asfortranarray(s)), ref)
    np.testing.assert_array_equal(cf.closed_form_columns(s.T)[0], ref)  # a transposed (non-contiguous) view
    s32 = s.astype(np.float32)
    np.testing.assert_array_equal(cf.brake_value(s32), cf.brake_value(s32.astype(np.float64)))
    assert cf.constant_value(np.zeros((0, 6))).shape == (0,)
    assert cf.closed_form_columns(np.zeros((6, 0)))[0].shape == (0,)
    np.testing.assert_array_equal(cf.constant_value(np.array([[10, 0, 0, 20, 0, 20]])), [(10 / A) ** 2 - 1])
    with pytest.raises(ValueError, match=r"shape \(N, 6\)"):
        cf.brake_value(np.zeros((3, 5)))
    with pytest.raises(ValueError, match=r"shape \(6, N\)"):
        cf.closed_form_columns(np.zeros((5, 6)))
    with pytest.raises(ValueError, match="real numbers"):
        cf.brake_value(np.zeros((2, 6), complex))
    with pytest.raises(ValueError, match="no closed form"):
        cf.closed_form_value("wc-hj", s)
    far = cf.closed_form_rows(row(1e6, -1e5, 0.0, 30.0, 0.0, 30.0))  # far apart, in parallel
    assert far[0][0] == far[1][0] == pytest.approx((1e6 / A) ** 2 + (1e5 / B) ** 2 - 1, rel=1e-15)


def test_l_at_oracle_is_the_target_function():
    """The references' own trajectory: at t = 0 they evaluate l(s) itself."""
    s = uniform_states(np.random.default_rng(12), 10)
    np.testing.assert_allclose(l_at(s, np.zeros((10, 1)), SPEC, True)[:, 0],
                               (s[:, 0] / A) ** 2 + (s[:, 1] / B) ** 2 - 1)

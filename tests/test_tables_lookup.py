"""The fused numba lookups against the numpy reference and scipy, at nodes, bounds and NaNs."""

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from loganalytics import tables
from loganalytics.tables import lookup as lk


def random_table(shape=(6, 5, 4, 5, 3, 4), seed=0, scale=10.0):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-20, 0, 6)
    hi = lo + rng.uniform(1, 30, 6)
    axes = tuple(np.linspace(a, b, n) for a, b, n in zip(lo, hi, shape, strict=True))
    values = (scale * rng.normal(size=shape)).astype(np.float32)
    return tables.ValueTable("wc-hj", axes, values, {})


def in_grid_states(table, n, seed=1):
    rng = np.random.default_rng(seed)
    return rng.uniform(table.lo, table.hi, size=(n, 6))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_kernel_matches_numpy_reference_and_scipy(seed, dtype):
    table = random_table(seed=seed)
    states = in_grid_states(table, 5000, seed=seed + 10).astype(dtype)
    values, inside = table.lookup(states)
    assert values.dtype == np.float32 and inside.dtype == np.bool_ and inside.all()
    ref, ref_inside = lk.lookup_numpy(table, states)
    np.testing.assert_array_equal(inside, ref_inside)
    np.testing.assert_allclose(values, ref, rtol=0, atol=1e-5)
    rgi = RegularGridInterpolator(table.axes, table.values.astype(np.float64), method="linear")
    assert np.max(np.abs(values - rgi(states.astype(np.float64)))) < 1e-5
    np.testing.assert_array_equal(table.value(states), values)
    np.testing.assert_array_equal(table.inside(states), inside)


def test_exact_at_grid_nodes():
    table = random_table(shape=(4, 3, 3, 4, 2, 3), seed=3)
    mesh = np.meshgrid(*table.axes, indexing="ij")
    nodes = np.stack([m.reshape(-1) for m in mesh], axis=1)
    values, inside = table.lookup(nodes)
    assert inside.all()
    np.testing.assert_array_equal(values, table.values.reshape(-1))


def test_inside_flags_at_bounds_nan_and_outside():
    table = random_table(seed=4)
    mid = (table.lo + table.hi) / 2
    span = table.hi - table.lo
    rows = {
        "centre": mid,
        "upper corner": table.hi,
        "lower corner": table.lo,
        "upper bound in float32": np.where(np.arange(6) == 2, table.hi.astype(np.float32), mid),
        "beyond upper": np.where(np.arange(6) == 3, table.hi + 1e-3 * span, mid),
        "below lower": np.where(np.arange(6) == 0, table.lo - 1e-3 * span, mid),
        "nan": np.where(np.arange(6) == 5, np.nan, mid),
        "inf": np.where(np.arange(6) == 1, np.inf, mid),
        "-inf": np.where(np.arange(6) == 4, -np.inf, mid),
    }
    states = np.stack(list(rows.values()))
    values, inside = table.lookup(states)
    expect = np.array([True, True, True, True, False, False, False, False, False])
    np.testing.assert_array_equal(inside, expect)
    np.testing.assert_array_equal(table.inside(states), expect)
    np.testing.assert_array_equal(lk.lookup_numpy(table, states)[1], expect)
    assert np.isnan(values[~expect]).all() and np.isfinite(values[expect]).all()
    assert values[1] == table.values[(-1,) * 6] and values[2] == table.values[(0,) * 6]
    assert np.isnan(table.gradient(states)[~expect]).all()


def test_gradient_of_affine_table_is_exact():
    rng = np.random.default_rng(5)
    axes = tuple(np.linspace(lo, lo + w, n) for lo, w, n in zip(rng.uniform(-5, 0, 6), rng.uniform(1, 5, 6),
                                                                 (4, 3, 5, 3, 4, 3), strict=True))
    coef = rng.normal(size=6)
    mesh = np.meshgrid(*axes, indexing="ij")
    values = (sum(c * m for c, m in zip(coef, mesh, strict=True)) + 0.5).astype(np.float32)
    table = tables.ValueTable("brake", axes, values, {})
    states = np.concatenate([in_grid_states(table, 2000, seed=6), table.lo[None], table.hi[None]])
    grad = table.gradient(states)
    np.testing.assert_allclose(grad, np.broadcast_to(coef, grad.shape), rtol=0, atol=1e-4)
    # central differences of value() inside the box agree with the same gradient
    eps = 1e-3 * table.spacing
    inner = in_grid_states(table, 200, seed=7) * 0.8 + 0.1 * (table.lo + table.hi)
    fd = np.stack([(table.value(inner + eps * e) - table.value(inner - eps * e)) / (2 * eps[d])
                   for d, e in enumerate(np.eye(6))], axis=1)
    np.testing.assert_allclose(fd, np.broadcast_to(coef, fd.shape), atol=5e-2)


def test_gradient_matches_numpy_reference_on_random_table():
    table = random_table(seed=8)
    states = in_grid_states(table, 3000, seed=9)
    np.testing.assert_allclose(table.gradient(states), lk.gradient_numpy(table, states), rtol=1e-9, atol=1e-9)


def test_gradient_is_the_interpolant_slope_inside_a_cell():
    table = random_table(seed=10)
    # a state in the middle of one cell: the interpolant is smooth there, so finite differences
    # (on the float64 numpy reference, no float32 rounding) converge to the analytic gradient
    s = (table.lo + table.spacing * (np.array([1, 2, 1, 2, 0, 1]) + 0.37))[None]
    h = 1e-6 * table.spacing
    ref = np.zeros(6)
    for d in range(6):
        e = np.eye(6)[d] * h[d]
        up = _ref_value_f64(table, s + e)
        dn = _ref_value_f64(table, s - e)
        ref[d] = (up - dn) / (2 * h[d])
    np.testing.assert_allclose(table.gradient(s)[0], ref, rtol=1e-5, atol=1e-6)


def _ref_value_f64(table, states):
    rgi = RegularGridInterpolator(table.axes, table.values.astype(np.float64))
    return float(rgi(states)[0])


@pytest.mark.parametrize("bad", [np.zeros(6), np.zeros((3, 5)), np.zeros((2, 6, 1)), np.array([["a"] * 6])])
def test_state_shape_and_dtype_are_validated(bad):
    table = random_table()
    for method in (table.value, table.inside, table.lookup, table.gradient, table.safe_controls):
        with pytest.raises(ValueError, match="states must"):
            method(bad)


def test_empty_noncontiguous_and_integer_inputs():
    table = random_table(seed=11)
    v, ins = table.lookup(np.zeros((0, 6)))
    assert v.shape == (0,) and ins.shape == (0,) and table.gradient(np.zeros((0, 6))).shape == (0, 6)
    states = in_grid_states(table, 100, seed=12)
    wide = np.zeros((100, 12))
    wide[:, ::2] = states
    np.testing.assert_array_equal(table.value(wide[:, ::2]), table.value(states))
    ints = np.round(states).clip(np.ceil(table.lo), np.floor(table.hi)).astype(np.int64)
    np.testing.assert_array_equal(table.value(ints), table.value(ints.astype(np.float64)))


def test_cell_ordered_pass_gives_identical_results():
    table = random_table(shape=(7, 6, 3, 4, 3, 4), seed=13)
    states = in_grid_states(table, 20_000, seed=14)
    states[::97] = np.nan
    states[5::89, 0] = table.hi[0] + 1.0
    states[7::83, 1] = -1e300
    plain = lk.lookup(table, states, order=False)
    ordered = lk.lookup(table, states, order=True)
    np.testing.assert_array_equal(plain[0], ordered[0])
    np.testing.assert_array_equal(plain[1], ordered[1])
    perm = lk._slab_order(states, table.lo, lk.grid_params(table)[4], lk.grid_params(table)[5])
    assert np.array_equal(np.sort(perm), np.arange(len(states)))


def test_default_path_orders_large_batches_on_large_tables(monkeypatch):
    table = random_table(seed=15)
    states = in_grid_states(table, 3000, seed=16).astype(np.float32)
    states[::50] = np.nan
    calls = []
    real = lk._slab_order
    monkeypatch.setattr(lk, "_slab_order", lambda *a: calls.append(1) or real(*a))
    monkeypatch.setattr(lk, "ORDER_MIN_TABLE_BYTES", table.values.nbytes + 1)
    table.lookup(states)
    assert not calls  # table below the threshold: plain order
    monkeypatch.setattr(lk, "ORDER_MIN_TABLE_BYTES", 0)
    monkeypatch.setattr(lk, "ORDER_MIN_STATES", 1000)
    values, inside = table.lookup(states)
    assert calls
    ref, ref_inside = lk.lookup_numpy(table, states)
    np.testing.assert_array_equal(inside, ref_inside)
    np.testing.assert_allclose(values, ref, atol=1e-5)


def _with_values(table, values, concept):
    return tables.ValueTable(concept, table.axes, values.astype(np.float32), {})


def test_table_set_fused_lookup_equals_each_tables_lookup_bit_for_bit():
    """Four concepts on one grid, interleaved: the same float32 values and flags as four separate lookups,
    including NaN, outside and boundary states."""
    import pickle

    base = random_table(seed=4)
    rng = np.random.default_rng(5)
    members = {c: _with_values(base, rng.normal(size=base.shape) * 3, c)
               for c in ("wc-hj", "hocbf-hj", "brake", "constant")}
    stack = tables.TableSet(members)
    assert stack.stack is not None and stack.stack.values.shape == (*base.shape, 4)
    states = np.concatenate([in_grid_states(base, 3000, seed=6), rng.uniform(base.lo - 3, base.hi + 3, (3000, 6)),
                             np.stack([base.lo, base.hi, np.full(6, np.nan)])])
    states[5, 3] = np.nan
    values, inside = stack.lookup(states.T)
    assert values.shape == inside.shape == (4, len(states)) and values.dtype == np.float32
    for k, table in enumerate(members.values()):
        want_v, want_in = table.lookup(states)
        np.testing.assert_array_equal(inside[k], want_in)
        np.testing.assert_array_equal(values[k], want_v)  # NaN where outside, in both
    assert 0 < inside[0].mean() < 1
    again = pickle.loads(pickle.dumps(stack))  # the stack is rebuilt, not shipped
    assert list(again) == list(stack) and again._stack is False
    np.testing.assert_array_equal(again.lookup(states.T)[0], values)


def test_table_set_falls_back_to_separate_lookups_when_grids_differ():
    a, b = random_table(seed=7), random_table(shape=(4, 4, 3, 3, 3, 3), seed=8)
    both = tables.TableSet({"wc-hj": a, "brake": _with_values(b, b.values, "brake")})
    assert both.stack is None
    states = in_grid_states(a, 500, seed=9)
    values, inside = both.lookup(states.T)
    np.testing.assert_array_equal(values[0], a.lookup(states)[0])
    np.testing.assert_array_equal(inside[1], b.lookup(states)[1])

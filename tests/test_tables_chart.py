"""The relative-speed chart (last stored axis dv = v_b - v_a): physical lookups, gradients by the
chain rule, the fused stack, safe controls, the format, and version-1 files that still load."""

import json
import zipfile

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from loganalytics import tables
from loganalytics.spec import ConceptSpec
from loganalytics.tables import lookup as lk

SHAPE = (6, 5, 4, 7, 3, 6)
LO = np.array([-20.0, -8.0, -0.6, 0.0, -0.6, -15.0])
HI = np.array([20.0, 8.0, 0.6, 45.0, 0.6, 15.0])


def smooth(dx, dy, th_a, v_a, th_b, v_b):
    """A function of the physical state with a known gradient: affine in dx, dy and the headings
    (the interpolant is exact there), curved in both speeds (where the chain rule acts)."""
    return (0.1 * dx - 0.2 * dy + 0.5 * th_a - 0.3 * th_b + np.sin(v_a / 9.0) + 0.1 * (v_b - v_a) ** 2 / 15.0
            + 0.002 * v_a * v_b)


def relative_table(shape=SHAPE, seed=0, concept="wc-hj", values=None):
    axes = tuple(np.linspace(a, b, n) for a, b, n in zip(LO, HI, shape, strict=True))
    if values is None:
        values = np.random.default_rng(seed).normal(size=shape).astype(np.float32)
    return tables.ValueTable(concept, axes, values, ConceptSpec().to_dict(), chart="relative")


def physical_states(n, seed=1):
    """Physical states whose chart coordinates lie inside the grid box."""
    rng = np.random.default_rng(seed)
    chart = rng.uniform(LO, HI, size=(n, 6))
    chart[:, 5] += chart[:, 3]
    return chart


def test_physical_lookup_equals_direct_evaluation_in_the_chart():
    table = relative_table()
    assert table.relative and table.axis_names[-1] == "dv"
    states = physical_states(3000)
    values, inside = table.lookup(states)
    assert inside.all()
    chart = states.copy()
    chart[:, 5] = states[:, 5] - states[:, 3]  # formed here, independently of the kernels
    rgi = RegularGridInterpolator(table.axes, table.values.astype(np.float64))
    np.testing.assert_allclose(values, rgi(chart), atol=1e-5)
    ref, ref_in = lk.lookup_numpy(table, states)
    np.testing.assert_allclose(values, ref, atol=1e-5)
    np.testing.assert_array_equal(inside, ref_in)
    # at the nodes: exactly the stored values (physical v_b = v_a + dv)
    nodes = table.node_states()
    np.testing.assert_allclose(table.value(nodes), table.values.reshape(-1), atol=1e-6)


def test_inside_is_decided_on_dv_not_on_v_b():
    table = relative_table()
    base = np.array([0.0, 0.0, 0.0, 20.0, 0.0, 20.0])
    ok = base.copy()
    ok[5] = 34.9  # dv = 14.9 inside; v_b itself beyond any v_b-axis of 0..30
    out = base.copy()
    out[5] = 35.5  # dv = 15.5 outside
    low = base.copy()
    low[3], low[5] = 40.0, 24.5  # dv = -15.5
    got = table.inside(np.stack([ok, out, low]))
    np.testing.assert_array_equal(got, [True, False, False])
    np.testing.assert_array_equal(table.lookup(np.stack([ok, out, low]))[1], got)


def test_gradient_is_physical_chain_rule_and_matches_finite_differences():
    # A fine table of a smooth physical function: the interpolant's physical gradient must match
    # the function's (central differences of the function, not of the table).
    shape = (3, 3, 3, 61, 3, 41)
    axes = tuple(np.linspace(a, b, n) for a, b, n in zip(LO, HI, shape, strict=True))
    mesh = np.meshgrid(*axes, indexing="ij")
    vals = smooth(mesh[0], mesh[1], mesh[2], mesh[3], mesh[4], mesh[3] + mesh[5]).astype(np.float32)
    table = relative_table(shape, values=vals)
    rng = np.random.default_rng(3)
    chart = rng.uniform(LO + 0.1 * (HI - LO), HI - 0.1 * (HI - LO), size=(400, 6))
    states = chart.copy()
    states[:, 5] += states[:, 3]
    grad = table.gradient(states)
    eps = 1e-4
    fd = np.empty_like(grad)
    for d in range(6):
        step = np.zeros(6)
        step[d] = eps
        fd[:, d] = (smooth(*(states + step).T) - smooth(*(states - step).T)) / (2 * eps)
    # multilinear on cells of h: the gradient error is O(h) times the second derivatives
    np.testing.assert_allclose(grad, fd, atol=0.03)
    np.testing.assert_allclose(grad, lk.gradient_numpy(table, states), atol=1e-9)
    # and against finite differences of the table's own physical lookup (away from cell faces, linear there)
    small = 1e-3
    for d in (3, 5):
        step = np.zeros(6)
        step[d] = small
        own = (table.value(states + step).astype(np.float64) - table.value(states - step)) / (2 * small)
        np.testing.assert_allclose(grad[:, d], own, atol=2e-2)


def test_stack_matches_single_lookups_and_refuses_mixed_charts():
    a, b = relative_table(seed=0), relative_table(seed=1, concept="hocbf-hj")
    states = physical_states(2000, seed=5)
    ts = tables.TableSet({"wc-hj": a, "hocbf-hj": b})
    assert ts.stack is not None and ts.stack.rel == 1
    values, inside = ts.lookup(np.ascontiguousarray(states.T))
    np.testing.assert_array_equal(values[0], a.value(states))
    np.testing.assert_array_equal(values[1], b.value(states))
    assert inside.all()
    phys = tables.ValueTable("brake", a.axes, a.values, a.spec)  # same numbers, physical chart
    assert tables.TableStack.of({"wc-hj": a, "brake": phys}) is None
    mixed = tables.TableSet({"wc-hj": a, "brake": phys})
    v2, _ = mixed.lookup(np.ascontiguousarray(states.T))
    np.testing.assert_array_equal(v2[0], a.value(states))
    np.testing.assert_array_equal(v2[1], phys.value(states))


def test_safe_controls_use_the_physical_gradient():
    table = relative_table()
    states = physical_states(200, seed=7)
    p = table.gradient(states)
    sc = table.safe_controls(states)
    L = ConceptSpec().wheelbase
    np.testing.assert_allclose(sc.normal[:, 1], p[:, 3])
    np.testing.assert_allclose(sc.normal[:, 0], p[:, 2] * states[:, 3] / L)


def test_format_round_trip_records_the_chart(tmp_path):
    table = relative_table()
    path = tables.save(table, tmp_path)
    header = tables.read_header(path)
    assert header["format_version"] == tables.FORMAT_VERSION == 2
    assert [a["name"] for a in header["axes"]][-1] == "dv"
    back = tables.load(path)
    assert back.chart == "relative" and back == table
    states = physical_states(100)
    np.testing.assert_array_equal(back.value(states), table.value(states))


def _write_v1(table, path):
    """A version-1 file as the previous release wrote it: physical axes, format_version 1."""
    header = {"format": tables.FORMAT_NAME, "format_version": 1, **table.header(),
              "values": {"dtype": "float32", "shape": list(table.shape)}, "checksum": table.checksum}
    with open(path, "wb") as fh:
        np.savez_compressed(fh, values=table.values, header=np.frombuffer(json.dumps(header).encode(), np.uint8))
    return path


def test_version_1_physical_tables_still_load_and_look_up(tmp_path):
    axes = tuple(np.linspace(a, b, n) for a, b, n in
                 zip((-20, -8, -1.2, 0, -1.2, 0), (20, 8, 1.2, 30, 1.2, 30), (5, 4, 3, 4, 3, 5), strict=True))
    values = np.random.default_rng(2).normal(size=(5, 4, 3, 4, 3, 5)).astype(np.float32)
    old = tables.ValueTable("wc-hj", axes, values, ConceptSpec().to_dict())
    path = _write_v1(old, tmp_path / "old.npz")
    with zipfile.ZipFile(path) as z:
        assert json.loads(np.load(z.open("header.npy")).tobytes())["format_version"] == 1
    back = tables.load(path)
    assert back.chart == "physical" and back.axis_names[-1] == "v_b" and back.checksum == old.checksum
    rng = np.random.default_rng(4)
    states = rng.uniform(back.lo, back.hi, size=(500, 6))
    rgi = RegularGridInterpolator(axes, values.astype(np.float64))
    np.testing.assert_allclose(back.value(states), rgi(states), atol=1e-5)
    np.testing.assert_allclose(back.gradient(states), lk.gradient_numpy(old, states), atol=1e-9)


def test_a_dv_axis_in_a_version_1_file_is_refused(tmp_path):
    table = relative_table()
    path = _write_v1(table, tmp_path / "bad.npz")
    with pytest.raises(Exception, match="expected 'v_b'"):
        tables.load(path)

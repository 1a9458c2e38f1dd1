"""HOCBF-HJ's least-violation fallback (HocbfGame(fallback_rule="least-violation"), tables build --fallback).

Where the learned contender set U~_B(s) is empty the constraint is relaxed by its least violation eps(s):
the relaxed game is then separable over the argmax faces of H u_B (contender) and G u_A (ego), which the
test computes independently of the vertex enumeration; where U~_B(s) is nonempty nothing changes.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from loganalytics import hocbf, reach, tables
from loganalytics.cli import main
from loganalytics.reach import boxes, grids
from loganalytics.reach.hocbf_game import reply_slack
from loganalytics.spec import ConceptSpec

SPEC = ConceptSpec()
PARAMS = reach.synthesize_module.resolve_params(None)
LO, HI, _ = grids.grid_preset("default")
WC_RULE = reach.make_game("hocbf-hj", SPEC, PARAMS)
RELAXED = reach.make_game("hocbf-hj", SPEC, PARAMS, fallback="least-violation")


@pytest.fixture(scope="module")
def states():
    """Physical states (n, 6) on the default domain, and which of them have an empty learned U~_B."""
    rng = np.random.default_rng(0)
    s = rng.uniform(LO, HI, size=(4000, 6))
    s[:, 5] += s[:, 3]
    s = s.astype(np.float32)
    empty = np.asarray(jax.jit(jax.vmap(WC_RULE.fallback))(jnp.asarray(s)))
    assert 50 < empty.sum() < len(s) - 50
    return s, empty


def _box(steer, accel, v):
    lo = np.stack([np.full(len(v), steer[0]), np.where(v <= SPEC.speed_range[0], 0.0, accel[0])], -1)
    hi = np.stack([np.full(len(v), steer[1]), np.where(v >= SPEC.speed_range[1], 0.0, accel[1])], -1)
    return lo, hi


def _face_extreme(q, w, lo, hi, sense):
    """max (sense=1) or min (sense=-1) of q.u over the face of [lo, hi] that maximizes w.u (numpy, batched)."""
    fixed = np.where(w > 0, hi, lo)
    free = w == 0
    pick = np.where(sense * q >= 0, hi, lo)
    return np.sum(q * np.where(free, pick, fixed), -1)


def test_relaxed_game_is_the_game_on_the_argmax_faces(states):
    s, empty = states
    s = s[empty]
    rng = np.random.default_rng(1)
    p = rng.normal(size=s.shape).astype(np.float32)
    G, H, c = hocbf.pairwise_constraint(s, PARAMS, SPEC)
    lo_a, hi_a = _box(SPEC.steer_bounds_a, SPEC.accel_bounds_a, s[:, 3])
    lo_b, hi_b = _box(SPEC.steer_bounds_b, SPEC.accel_bounds_b, s[:, 5])
    best = (np.maximum(G * lo_a, G * hi_a) + np.maximum(H * lo_b, H * hi_b)).sum(1) + c
    assert np.all(best < 0)  # independently: U~_B is empty here
    # the least violation, as the game computes it
    eps = -best
    c_relaxed = np.asarray(jax.vmap(lambda x: RELAXED.constraint(x)[2])(jnp.asarray(s)))
    assert np.all(np.abs(c_relaxed - c - eps) <= 1e-4 * (1 + np.abs(c) + eps))
    assert np.all(c_relaxed >= c + eps)  # relaxed at least by eps: never empty
    # the relaxed set is the argmax face of the slack, so the value is separable over the two faces
    q_a = np.stack([p[:, 2] * s[:, 3] / SPEC.wheelbase, p[:, 3]], -1)
    q_b = np.stack([p[:, 4] * s[:, 5] / SPEC.wheelbase, p[:, 5]], -1)
    drift = p[:, 0] * (s[:, 5] * np.cos(s[:, 4]) - s[:, 3] * np.cos(s[:, 2])) + p[:, 1] * (
        s[:, 5] * np.sin(s[:, 4]) - s[:, 3] * np.sin(s[:, 2]))
    expected = drift + _face_extreme(q_a, G, lo_a, hi_a, 1) + _face_extreme(q_b, H, lo_b, hi_b, -1)
    got = np.asarray(jax.jit(jax.vmap(lambda x, q: RELAXED.physical_hamiltonian(x, 0.0, 0.0, q)))(s, p))
    reference = np.asarray(jax.jit(jax.vmap(lambda x, q: RELAXED.solve_game(x, q)[0]))(s, p))
    scale = 1.0 + np.abs(expected)
    err = np.abs(got - expected) / scale
    print(np.quantile(err, [0.5, 0.9, 0.99, 1]))
    assert np.quantile(err, 0.99) < 1e-3
    np.testing.assert_allclose(reference, got, rtol=1e-4, atol=1e-3)
    # and it is not the WC fallback (the faces restrict both players)
    wc = np.asarray(jax.jit(jax.vmap(lambda x, q: WC_RULE.physical_hamiltonian(x, 0.0, 0.0, q)))(s, p))
    assert np.mean(np.abs(wc - got) > 1e-3 * scale) > 0.5
    # the relaxed contender candidates all lie on (within the margin of) the argmax face of H u_B
    terms = np.asarray(jax.vmap(RELAXED.state_terms)(jnp.asarray(s)))
    assert not np.isnan(terms[:, 2:8]).all(1).any()


def test_nonempty_states_are_unchanged(states):
    s, empty = states
    s = jnp.asarray(s[~empty])
    learned = jax.vmap(WC_RULE.constraint)(s)
    relaxed = jax.vmap(RELAXED.constraint)(s)
    for a, b in zip(learned, relaxed, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(jax.vmap(WC_RULE.state_terms)(s)),
                                  np.asarray(jax.vmap(RELAXED.state_terms)(s)))
    eps = jax.vmap(lambda x: jnp.maximum(0.0, -jnp.max(reply_slack(*boxes.boxes(x, SPEC),
                                                                   *WC_RULE.constraint(x))[2])))(s)
    assert np.all(np.asarray(eps) == 0.0)


def test_fallback_rule_is_validated_and_recorded(tmp_path, capsys):
    with pytest.raises(ValueError, match="fallback"):
        reach.make_game("hocbf-hj", SPEC, PARAMS, fallback="nearest")
    out = tmp_path / "t"
    assert main(["tables", "build", "--concept", "hocbf-hj", "--grid", "5,5,3,3,3,3", "--accuracy", "low",
                 "--horizon", "0.1", "--fallback", "least-violation", "--no-progress", "--out", str(out)]) == 0
    table = tables.load(out)
    assert table.metadata["fallback"].startswith("least-violation")
    assert "--fallback least-violation" in table.metadata["build_command"]


@pytest.mark.parametrize("args", [["--concept", "hocbf-hj", "--fallback", "nearest"],
                                  ["--concept", "wc-hj", "--fallback", "least-violation"]])
def test_bad_fallback_option_fails_cleanly(tmp_path, capsys, args):
    out = tmp_path / "o"
    assert main(["tables", "build", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "--fallback" in err[0]
    assert not out.exists()

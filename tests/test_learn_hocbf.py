"""HOCBF learner: loss terms on hand-made numbers, worst-case contender vertex, fit/evaluate API."""

import itertools

import jax.numpy as jnp
import numpy as np
import pytest

from loganalytics import hocbf
from loganalytics.hocbf import AlphaFamily
from loganalytics.learn import hocbf as learn

# A 1-D double integrator (position p, velocity v) with a contender pushing the acceleration:
# x' = (v, 0) + (0, 1) u_A + (0, 2) u_B, barrier b = p (relative degree 2).
DI = hocbf.ControlAffineSystem(
    f=lambda x: jnp.stack([x[1], 0.0 * x[1]]),
    g=lambda x: jnp.array([[0.0], [1.0]]),
    h=lambda x: jnp.array([[0.0], [2.0]]),
)
DI_BARRIER = lambda x: x[0]  # noqa: E731


def di_terms(states, u_a, u_b, k1, k2):
    """Closed form for linear alphas: psi1 = v + k1 p, r = u_A + 2 u_B + k1 v + k2 psi1."""
    p, v = states[:, 0], states[:, 1]
    psi1 = v + k1 * p
    return u_a[:, 0] + 2 * u_b[:, 0] + k1 * v + k2 * psi1, psi1


def manual_loss(r, psi, betas, params):
    b1, b2, b3, b4, b5 = betas
    per = (-b1 * np.minimum(r, 0) + b2 * np.maximum(np.tanh(r), 0)
           + b3 * (-np.minimum(psi, 0) + b4 * np.maximum(np.tanh(psi), 0)))
    return per.mean() + b5 * np.sum(np.square(params))


STATES = np.array([[1.0, -2.0], [0.5, 0.1], [-0.2, 0.3], [2.0, 1.0]], np.float32)
U_A = np.array([[0.4], [-1.0], [2.0], [-3.0]], np.float32)
U_B = np.array([[0.1], [0.2], [-0.5], [0.0]], np.float32)


def raw_linear(k1, k2):
    return AlphaFamily.unconstrain(jnp.asarray([[k1], [k2]], jnp.float32))


@pytest.mark.parametrize("betas", [learn.PAPER_BETAS, (2.0, 0.5, 0.3, 0.7, 0.1)])
def test_loss_matches_hand_computation(betas):
    k1, k2 = 0.8, 1.5
    batch, mode = learn.make_batch(STATES, U_A, system=DI, u_b=U_B)
    assert mode == "given"
    r, psi = di_terms(STATES, U_A, U_B, k1, k2)
    # hand check of one sample: p=1, v=-2, u=0.4, d=0.1: psi1 = -2 + 0.8 = -1.2; r = 0.4 + 0.2 - 1.6 - 1.8 = -2.8
    assert psi[0] == pytest.approx(-1.2) and r[0] == pytest.approx(-2.8)
    got = float(learn.hocbf_loss(raw_linear(k1, k2), batch, DI_BARRIER, DI, "linear", betas))
    assert got == pytest.approx(manual_loss(r, psi, betas, [k1, k2]), rel=1e-5)
    got_r, got_psi = learn.sample_terms(jnp.asarray([[k1], [k2]]), batch, DI_BARRIER, DI, "linear")
    np.testing.assert_allclose(np.asarray(got_r), r, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(got_psi), psi, rtol=1e-5, atol=1e-6)


def test_each_term_switches_on_its_own():
    """Only violation terms for violated samples, only saturated-satisfaction terms for satisfied ones."""
    k1, k2 = 1.0, 1.0
    batch, _ = learn.make_batch(STATES, U_A, system=DI, u_b=U_B)
    r, psi = di_terms(STATES, U_A, U_B, k1, k2)
    raw = raw_linear(k1, k2)
    only = lambda i: tuple(1.0 if j == i else 0.0 for j in range(5))  # noqa: E731
    loss = lambda b: float(learn.hocbf_loss(raw, batch, DI_BARRIER, DI, "linear", b))  # noqa: E731
    assert loss(only(0)) == pytest.approx(np.mean(np.maximum(-r, 0)), rel=1e-5)
    assert loss(only(1)) == pytest.approx(np.mean(np.maximum(np.tanh(r), 0)), rel=1e-5)
    assert loss(only(2)) == pytest.approx(np.mean(np.maximum(-psi, 0)), rel=1e-5)
    both = np.maximum(-psi, 0) + np.maximum(np.tanh(psi), 0)
    assert loss((0, 0, 1.0, 1.0, 0)) == pytest.approx(np.mean(both), rel=1e-5)
    assert loss(only(4)) == pytest.approx(k1**2 + k2**2, rel=1e-4)


def test_negative_examples_add_hinge_terms_averaged_separately():
    k1, k2 = 0.8, 1.5
    neg_states = np.array([[3.0, 1.0], [-1.0, -1.0]], np.float32)
    neg_u = np.array([[1.0], [-2.0]], np.float32)
    neg_ub = np.array([[0.0], [0.5]], np.float32)
    batch, _ = learn.make_batch(STATES, U_A, system=DI, u_b=U_B, negatives=(neg_states, neg_u, neg_ub))
    r, psi = di_terms(STATES, U_A, U_B, k1, k2)
    rn, psin = di_terms(neg_states, neg_u, neg_ub, k1, k2)
    betas = (1.0, 0.01, 0.5, 0.01, 0.0)
    want = manual_loss(r, psi, betas, [0, 0]) + np.mean(1.0 * np.maximum(rn, 0) + 0.5 * np.maximum(psin, 0))
    got = float(learn.hocbf_loss(raw_linear(k1, k2), batch, DI_BARRIER, DI, "linear", betas))
    assert got == pytest.approx(want, rel=1e-5)


def test_worst_case_vertex_matches_brute_force():
    rng = np.random.default_rng(3)
    H = rng.normal(size=(200, 3)).astype(np.float32)
    H[::7, 1] = 0.0
    lo = rng.uniform(-2, 0, size=(200, 3)).astype(np.float32)
    hi = lo + rng.uniform(0, 3, size=(200, 3)).astype(np.float32)
    u = np.asarray(learn.worst_case_contender(H, lo, hi))
    got = np.sum(H * u, axis=1)
    corners = np.array(list(itertools.product([0, 1], repeat=3)))
    brute = np.min([np.sum(H * np.where(c, hi, lo), axis=1) for c in corners], axis=0)
    np.testing.assert_allclose(got, brute, rtol=1e-6, atol=1e-6)
    assert np.all((u >= lo) & (u <= hi))


def test_box_and_interval_contender_modes_agree_with_explicit_worst_case():
    k1, k2 = 0.8, 1.5
    raw = raw_linear(k1, k2)
    box, mode = learn.make_batch(STATES, U_A, system=DI, u_b=("box", [-1.0], [0.5]))
    assert mode == "box"
    # H = 2 > 0 everywhere: the worst case is the lower bound.
    worst, _ = learn.make_batch(STATES, U_A, system=DI, u_b=np.full((4, 1), -1.0, np.float32))
    for betas in (learn.PAPER_BETAS, (1, 1, 1, 1, 0)):
        a = float(learn.hocbf_loss(raw, box, DI_BARRIER, DI, "linear", betas))
        b = float(learn.hocbf_loss(raw, worst, DI_BARRIER, DI, "linear", betas))
        assert a == pytest.approx(b, rel=1e-6)
    lo, hi = U_B - 0.3, U_B + 0.2
    interval, mode = learn.make_batch(STATES, U_A, system=DI, u_b=("interval", lo, hi))
    assert mode == "interval"
    r_int, _ = learn.sample_terms(jnp.asarray([[k1], [k2]]), interval, DI_BARRIER, DI, "linear")
    r_want, _ = di_terms(STATES, U_A, lo, k1, k2)
    np.testing.assert_allclose(np.asarray(r_int), r_want, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(
    "u_b,match",
    [
        (None, "pass u_b"),
        (np.zeros((3, 1)), "shape"),
        (("box", [1.0], [0.0]), "lo <= hi"),
        (("box", [0.0, 0.0], [1.0, 1.0]), "shape"),
        (("ellipse", [0.0], [1.0]), "mode"),
        (np.full((4, 1), np.nan), "NaN"),
    ],
)
def test_bad_contender_specs_rejected(u_b, match):
    with pytest.raises(ValueError, match=match):
        learn.make_batch(STATES, U_A, system=DI, u_b=u_b)


def test_nan_demonstrations_rejected():
    bad = STATES.copy()
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        learn.make_batch(bad, U_A, system=DI, u_b=U_B)


def di_demos(k1, k2, n=400, seed=0):
    """Demonstrations of the double integrator driven to the GT (linear) HOCBF boundary or beyond."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.0, 4.0, n)
    v = rng.uniform(-2.0, 2.0, n)
    v = np.maximum(v, -k1 * p + rng.uniform(0, 0.5, n))  # psi1 >= 0
    states = np.stack([p, v], 1).astype(np.float32)
    u_b = rng.uniform(-0.2, 0.2, (n, 1)).astype(np.float32)
    # the tightest control satisfying the GT constraint (r = 0) plus a random margin on half the samples
    u = -(2 * u_b[:, 0] + k1 * v + k2 * (v + k1 * p)) + np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0, 2, n))
    return states, u[:, None].astype(np.float32), u_b


def test_fit_recovers_linear_alphas_and_records_provenance(tmp_path):
    k1, k2 = 0.7, 1.3
    states, u_a, u_b = di_demos(k1, k2)
    res = learn.fit(states, u_a, barrier=DI_BARRIER, system=DI, family="linear", u_b=u_b, steps=20_000, seed=4,
                    betas=(1.0, 0.001, 1.0, 0.001, 0.0), lr=0.01, progress=False, description="double integrator")
    assert res.params["family"] == "linear"
    assert res.params["alpha1"][0] == pytest.approx(k1, rel=0.1)
    assert res.params["alpha2"][0] == pytest.approx(k2, rel=0.1)
    prov = res.params["training"]
    assert prov["seed"] == 4 and prov["lr"] == 0.01 and prov["degree"] == 2 and prov["contender"] == "given"
    assert prov["steps"] == res.steps == len(res.loss_history) and prov["data"] == "double integrator"
    assert res.loss_history[-1] < res.loss_history[0]
    metrics = learn.evaluate(res.params, states, u_a, barrier=DI_BARRIER, system=DI, u_b=u_b)
    assert metrics["frac_constraint_satisfied"] > 0.95 and metrics["frac_psi_nonneg"] > 0.95
    back = hocbf.load_params(hocbf.save_params(tmp_path / "p.json", res.params))
    assert back["alpha1"] == res.params["alpha1"] and back["training"]["seed"] == 4


def test_fit_many_matches_fit_and_stops_each_config():
    states, u_a, u_b = di_demos(0.7, 1.3, n=100)
    common = dict(barrier=DI_BARRIER, system=DI, family="power", u_b=u_b, steps=1500, chunk=500, progress=False)
    configs = [{"betas": learn.PAPER_BETAS, "seed": 1}, {"betas": (1, 0.01, 1, 0.01, 0.01), "lr": 3e-3, "seed": 2}]
    many = learn.fit_many(states, u_a, configs=configs, **common)
    one = learn.fit(states, u_a, betas=(1, 0.01, 1, 0.01, 0.01), lr=3e-3, seed=2, **common)
    assert len(many) == 2
    np.testing.assert_allclose(many[1].params["alpha1"], one.params["alpha1"], rtol=1e-5)
    np.testing.assert_allclose(many[1].loss_history, one.loss_history, rtol=1e-5)
    assert many[0].params["training"]["betas"] == list(learn.PAPER_BETAS)
    # a huge tolerance converges after the second chunk
    fast = learn.fit(states, u_a, tol=10.0, **common)
    assert fast.converged and fast.steps == 1000


def test_minibatch_fit_runs_and_is_seeded():
    states, u_a, u_b = di_demos(0.7, 1.3, n=200)
    kw = dict(barrier=DI_BARRIER, system=DI, family="linear", u_b=u_b, steps=300, chunk=150, batch_size=32,
              progress=False)
    a = learn.fit(states, u_a, seed=5, **kw)
    b = learn.fit(states, u_a, seed=5, **kw)
    np.testing.assert_array_equal(a.loss_history, b.loss_history)
    assert a.params["training"]["batch_size"] == 32


@pytest.mark.parametrize("family,p", [("lc", [[0.5, 1.0, 2.0, 0.1], [0.3, 0.2, 1.5, 0.05]])])
def test_precomputed_jet_matches_the_general_psi_chain(family, p):
    """The relative-degree-2 fast path equals hocbf.constraint_terms, for the pair with a contender."""
    rng = np.random.default_rng(7)
    lo = np.array([-20, -8, -0.4, 0.5, -0.4, 0.5])
    hi = np.array([20, 8, 0.4, 30, 0.4, 30])
    states = rng.uniform(lo, hi, (256, 6)).astype(np.float32)
    u_a = rng.uniform(-1, 1, (256, 2)).astype(np.float32)
    system, barrier = hocbf.pairwise_system(), hocbf.pairwise_barrier()
    batch, _ = learn.make_batch(states, u_a, system=system, u_b=("box", [-0.05, -6.0], [0.05, 4.0]))
    p = jnp.asarray(p, jnp.float32)
    r0, psi0 = learn.sample_terms(p, batch, barrier, system, family)
    r1, psi1 = learn.sample_terms(p, learn.prepare(batch, barrier, system, 2), barrier, system, family)
    np.testing.assert_allclose(np.asarray(psi1), np.asarray(psi0), rtol=1e-4, atol=1e-4 * float(np.abs(psi0).max()))
    np.testing.assert_allclose(np.asarray(r1), np.asarray(r0), rtol=1e-4, atol=1e-4 * float(np.abs(r0).max()))


def test_negative_examples_shrink_the_learned_safe_set():
    """Negatives just inside the positives-only safe set are pushed out of it (psi_1 < 0)."""
    k1, k2 = 0.7, 1.3
    states, u_a, u_b = di_demos(k1, k2, n=200)
    kw = dict(barrier=DI_BARRIER, system=DI, family="linear", u_b=u_b, steps=4000, lr=0.01, progress=False)
    plain = learn.fit(states, u_a, **kw)
    a1 = plain.params["alpha1"][0]
    rng = np.random.default_rng(1)
    p = rng.uniform(1.0, 3.0, 50)
    neg_states = np.stack([p, -a1 * p + 0.05], 1).astype(np.float32)  # psi_1 = +0.05 under the plain fit
    neg = (neg_states, np.full((50, 1), -5.0, np.float32), np.zeros((50, 1), np.float32))
    with_neg = learn.fit(states, u_a, negatives=neg, **kw)
    assert with_neg.params["training"]["n_negative"] == 50
    ev_plain = learn.evaluate(plain.params, neg[0], neg[1], u_b=neg[2], barrier=DI_BARRIER, system=DI, atol=0.0)
    ev_neg = learn.evaluate(with_neg.params, neg[0], neg[1], u_b=neg[2], barrier=DI_BARRIER, system=DI, atol=0.0)
    assert ev_plain["frac_psi_nonneg"] > 0.9 and ev_neg["frac_psi_nonneg"] < 0.5
    assert with_neg.params["alpha1"][0] < a1

"""HOCBF core: autodiff Lie derivatives vs closed forms, relative degree, alpha families."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from loganalytics import hocbf
from loganalytics.spec import ConceptSpec

SPEC = ConceptSpec()
A, B = SPEC.ellipse
L = SPEC.wheelbase


def random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    lo = np.array([-20, -8, -0.4 * np.pi, 0.5, -0.4 * np.pi, 0.5])
    hi = np.array([20, 8, 0.4 * np.pi, 30, 0.4 * np.pi, 30])
    return rng.uniform(lo, hi, size=(n, 6)).astype(np.float32)


def closed_form(s):
    """Closed-form Lie derivatives of the ellipse barrier for the pair (docs/design.md §4)."""
    dx, dy, tha, va, thb, vb = s.T.astype(np.float64)
    dxd = vb * np.cos(thb) - va * np.cos(tha)
    dyd = vb * np.sin(thb) - va * np.sin(tha)
    lf_b = 2 * dx * dxd / A**2 + 2 * dy * dyd / B**2
    lf2_b = 2 * dxd**2 / A**2 + 2 * dyd**2 / B**2
    # d(Lf b)/d(state) restricted to the input channels
    d_tha = 2 * dx * (va * np.sin(tha)) / A**2 + 2 * dy * (-va * np.cos(tha)) / B**2
    d_va = 2 * dx * (-np.cos(tha)) / A**2 + 2 * dy * (-np.sin(tha)) / B**2
    d_thb = 2 * dx * (-vb * np.sin(thb)) / A**2 + 2 * dy * (vb * np.cos(thb)) / B**2
    d_vb = 2 * dx * np.cos(thb) / A**2 + 2 * dy * np.sin(thb) / B**2
    lglf_b = np.stack([d_tha * va / L, d_va], axis=1)
    lhlf_b = np.stack([d_thb * vb / L, d_vb], axis=1)
    return lf_b, lf2_b, lglf_b, lhlf_b


def test_lie_derivatives_match_closed_form():
    s = random_states(512)
    system = hocbf.pairwise_system(SPEC)
    b = hocbf.pairwise_barrier(SPEC)
    lf_b = jax.vmap(hocbf.lie_derivative(b, system.f))(s)
    lf2_b = jax.vmap(hocbf.lie_derivative(hocbf.lie_derivative(b, system.f), system.f))(s)
    lglf_b = jax.vmap(hocbf.lie_derivative(hocbf.lie_derivative(b, system.f), system.g))(s)
    lhlf_b = jax.vmap(hocbf.lie_derivative(hocbf.lie_derivative(b, system.f), system.h))(s)
    lg_b = jax.vmap(hocbf.lie_derivative(b, system.g))(s)
    want = closed_form(s)
    for got, exp in zip((lf_b, lf2_b, lglf_b, lhlf_b), want, strict=True):
        np.testing.assert_allclose(np.asarray(got), exp, rtol=2e-5, atol=2e-5 * np.abs(exp).max())
    assert np.all(np.asarray(lg_b) == 0.0)


def test_relative_degree_two_detected():
    system = hocbf.pairwise_system(SPEC)
    assert hocbf.relative_degree(hocbf.pairwise_barrier(SPEC), system, random_states(32)) == 2


def test_relative_degree_one_for_a_velocity_barrier():
    system = hocbf.pairwise_system(SPEC)
    assert hocbf.relative_degree(lambda s: s[3] - 5.0, system, random_states(8)) == 1


def test_relative_degree_raises_when_no_control_enters():
    system = hocbf.ControlAffineSystem(f=lambda x: jnp.zeros(2), g=lambda x: jnp.zeros((2, 1)))
    with pytest.raises(ValueError, match="no control enters"):
        hocbf.relative_degree(lambda x: x[0], system, np.ones((4, 2), np.float32), max_degree=3)


def test_pairwise_constraint_matches_closed_form_linear_alpha():
    s = random_states(256, seed=1)
    p1, p2 = 0.7, 1.3
    params = {"family": "linear", "alpha1": [p1], "alpha2": [p2]}
    G, H, c = hocbf.pairwise_constraint(s, params)
    psi1 = hocbf.effective_cbf(s, params)
    lf_b, lf2_b, lglf_b, lhlf_b = closed_form(s)
    b = (s[:, 0] / A) ** 2 + (s[:, 1] / B) ** 2 - 1
    want_psi1 = lf_b + p1 * b
    want_c = lf2_b + p1 * lf_b + p2 * want_psi1
    scale = np.abs(want_c).max()
    np.testing.assert_allclose(psi1, want_psi1, rtol=1e-4, atol=1e-5 * np.abs(want_psi1).max())
    np.testing.assert_allclose(c, want_c, rtol=1e-4, atol=1e-5 * scale)
    np.testing.assert_allclose(G, lglf_b, rtol=1e-4, atol=1e-5 * np.abs(lglf_b).max())
    np.testing.assert_allclose(H, lhlf_b, rtol=1e-4, atol=1e-5 * np.abs(lhlf_b).max())


def test_shapes_and_bad_states():
    params = {"family": "lc", "alpha1": [1, 1, 1, 1], "alpha2": [1, 1, 1, 1]}
    G, H, c = hocbf.pairwise_constraint(random_states(5), params)
    assert G.shape == (5, 2) and H.shape == (5, 2) and c.shape == (5,)
    with pytest.raises(ValueError, match=r"shape \(N, 6\)"):
        hocbf.pairwise_constraint(np.zeros((5, 4)), params)


@pytest.mark.parametrize(
    "family,params",
    [("linear", [0.3]), ("power", [0.54, 0.68]), ("power", [1.16, 1.11]), ("cubic", [0.2]),
     ("lc", [0.5, 1.0, 2.0, 0.1])],
)
def test_alpha_families_are_extended_class_k(family, params):
    fam = hocbf.alpha_family(family)
    x = jnp.linspace(-50.0, 50.0, 20001)
    y = np.asarray(fam(jnp.asarray(params), x), np.float64)
    assert float(fam(jnp.asarray(params), jnp.float32(0.0))) == 0.0
    assert np.all(np.diff(y) > 0), "alpha must be strictly increasing"
    assert y[0] < 0 < y[-1]
    grad0 = jax.grad(lambda v: fam(jnp.asarray(params), v))(0.0)
    assert np.isfinite(float(grad0))


def test_constrain_unconstrain_round_trip():
    p = jnp.asarray([0.54, 1.16, 3.0, 1e-3])
    back = hocbf.AlphaFamily.constrain(hocbf.AlphaFamily.unconstrain(p))
    np.testing.assert_allclose(np.asarray(back), np.asarray(p), rtol=1e-4)
    assert np.all(np.asarray(hocbf.AlphaFamily.constrain(jnp.asarray([-50.0, 0.0]))) > 0)


@pytest.mark.parametrize(
    "params,match",
    [
        ({"alpha1": [1], "alpha2": [1]}, "family"),
        ({"family": "quartic", "alpha1": [1], "alpha2": [1]}, "unknown alpha family"),
        ({"family": "linear", "alpha1": [1]}, "alpha2"),
        ({"family": "linear", "alpha1": [1, 2], "alpha2": [1]}, "needs 1"),
        ({"family": "linear", "alpha1": [-1], "alpha2": [1]}, "positive"),
        ({"family": "linear", "alpha1": [float("nan")], "alpha2": [1]}, "positive"),
    ],
)
def test_invalid_params_rejected(params, match):
    with pytest.raises(ValueError, match=match):
        hocbf.validate_params(params)


def test_params_file_round_trip_and_integrity(tmp_path):
    from loganalytics.errors import InputError

    path = hocbf.save_params(tmp_path / "p.json",
                             {"family": "power", "alpha1": [0.54, 0.68], "alpha2": [1.16, 1.11]}, seed=3)
    loaded = hocbf.load_params(path)
    assert loaded["alpha1"] == [0.54, 0.68] and loaded["seed"] == 3
    path.write_text(path.read_text().replace("0.54", "0.55"))
    with pytest.raises(InputError, match="checksum"):
        hocbf.load_params(path)
    (tmp_path / "hand.json").write_text('{"family": "linear", "alpha1": [1.0], "alpha2": [2.0]}')
    assert hocbf.load_params(tmp_path / "hand.json")["alpha2"] == [2.0]
    (tmp_path / "future.json").write_text('{"family": "linear", "alpha1": [1.0], "alpha2": [2.0], '
                                          '"format_version": 99}')
    with pytest.raises(InputError, match="version"):
        hocbf.load_params(tmp_path / "future.json")
    (tmp_path / "broken.json").write_text('{"family": ')
    with pytest.raises(InputError, match="JSON"):
        hocbf.load_params(tmp_path / "broken.json")

"""Pairwise joint dynamics (docs/design.md §3) and the concept spec."""

import jax.numpy as jnp
import numpy as np
import pytest

from loganalytics import dynamics
from loganalytics.spec import ConceptSpec, as_spec

SPEC = ConceptSpec()


def test_joint_dynamics_is_difference_of_two_cars():
    rng = np.random.default_rng(0)
    ego = rng.uniform([-5, -3, -1, 1], [5, 3, 1, 30], size=(64, 4)).astype(np.float32)
    other = rng.uniform([-5, -3, -1, 1], [5, 3, 1, 30], size=(64, 4)).astype(np.float32)
    u_a = rng.uniform([-0.05, -6], [0.05, 4], size=(64, 2)).astype(np.float32)
    u_b = rng.uniform([-0.05, -6], [0.05, 4], size=(64, 2)).astype(np.float32)
    s = dynamics.joint_state(ego, other)
    got = np.asarray(dynamics.pairwise_dynamics(s, u_a, u_b, SPEC))
    da = np.asarray(dynamics.car_dynamics(ego, u_a, SPEC))
    db = np.asarray(dynamics.car_dynamics(other, u_b, SPEC))
    want = np.stack([db[:, 0] - da[:, 0], db[:, 1] - da[:, 1], da[:, 2], da[:, 3], db[:, 2], db[:, 3]], axis=1)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


def test_batched_shapes():
    s = jnp.ones((7, 6))
    assert dynamics.f(s).shape == (7, 6)
    assert dynamics.g(s, SPEC).shape == (7, 6, 2)
    assert dynamics.h(s, SPEC).shape == (7, 6, 2)
    assert dynamics.g(jnp.ones(6), SPEC).shape == (6, 2)


def test_speed_saturates_at_physical_limits():
    s = jnp.array([[10.0, 0.0, 0.0, 0.0, 0.0, SPEC.speed_range[1]]])
    d = dynamics.pairwise_dynamics(s, jnp.array([[0.0, -5.0]]), jnp.array([[0.0, 3.0]]), SPEC)
    assert float(d[0, 3]) == 0.0, "a stopped car does not reverse"
    assert float(d[0, 5]) == 0.0, "a car at v_max does not speed up"
    d = dynamics.pairwise_dynamics(s, jnp.array([[0.0, 2.0]]), jnp.array([[0.0, -3.0]]), SPEC)
    assert float(d[0, 3]) == 2.0 and float(d[0, 5]) == -3.0


def test_spec_dict_round_trip_and_validation():
    spec = ConceptSpec(wheelbase=3.0, accel_bounds_b=(-8, 3))
    d = spec.to_dict()
    assert d["accel_bounds_b"] == [-8.0, 3.0]
    assert ConceptSpec.from_dict(d) == spec
    assert as_spec(d) == spec and as_spec(None) == ConceptSpec()
    for key in ("wheelbase", "horizon", "steer_bounds_a", "steer_bounds_b", "accel_bounds_a",
                "accel_bounds_b", "speed_range", "ellipse", "brake_decel"):
        assert key in d
    with pytest.raises(ValueError, match="unknown"):
        ConceptSpec.from_dict({"wheel_base": 2})
    with pytest.raises(ValueError, match="lo < hi"):
        ConceptSpec(accel_bounds_a=(3, -3))
    with pytest.raises(ValueError, match="contain 0"):
        ConceptSpec(accel_bounds_a=(1, 3))
    with pytest.raises(ValueError, match="lo <= hi"):
        ConceptSpec(steer_bounds_b=(0.1, -0.1))
    with pytest.raises(ValueError, match="contain 0"):
        ConceptSpec(steer_bounds_a=(0.01, 0.01))
    with pytest.raises(ValueError, match="lo < hi"):
        ConceptSpec(accel_bounds_b=(0, 0))  # only steering may be a single point
    assert ConceptSpec(steer_bounds_a=(0, 0), steer_bounds_b=(0, 0)).steer_bounds_b == (0.0, 0.0)
    with pytest.raises(ValueError, match="positive"):
        ConceptSpec(brake_decel=-6)

"""The scheme-independent oracles of loganalytics.reach.verify and ``loganalytics tables verify``."""

import dataclasses

import numpy as np
import pytest

from loganalytics import tables
from loganalytics.cli import main
from loganalytics.reach import synthesize, verify
from loganalytics.reach.closed_form import closed_form_value
from loganalytics.spec import ConceptSpec

SPEC = ConceptSpec()


def _brute_force(dx, dy, v_a, v_b, spec, n_accel=11, n_t=2001):
    """max over constant ego accelerations of min over constant contender accelerations of min_t l,
    by trapezoidal integration of the clipped speeds on a fine time grid (no bang-bang assumption)."""
    t = np.linspace(0.0, spec.horizon, n_t)
    dt = t[1] - t[0]

    def position(v0, bounds, a):
        v = np.clip(v0[:, None] + a * t[None, :], *spec.speed_range)
        return np.concatenate([np.zeros((v0.size, 1)), np.cumsum(0.5 * (v[:, 1:] + v[:, :-1]) * dt, 1)], 1)

    best = np.full(dx.size, -np.inf)
    for a_a in np.linspace(*spec.accel_bounds_a, n_accel):
        x_a = position(v_a, spec.accel_bounds_a, a_a)
        worst = np.full(dx.size, np.inf)
        for a_b in np.linspace(*spec.accel_bounds_b, n_accel):
            gap = dx[:, None] + position(v_b, spec.accel_bounds_b, a_b) - x_a
            worst = np.minimum(worst, ((gap / spec.ellipse[0]) ** 2).min(1))
        best = np.maximum(best, worst)
    return best + (dy / spec.ellipse[1]) ** 2 - 1.0


def test_exact_1d_game_matches_a_brute_force_over_constant_accelerations():
    rng = np.random.default_rng(3)
    n = 80
    dx, dy = rng.uniform(-20, 20, n), rng.uniform(-3, 3, n)
    v_a, v_b = rng.uniform(0, 45, n), rng.uniform(0, 45, n)
    v_a[:8], v_b[8:16], v_b[16:24] = 0.0, 45.0, 0.0  # speeds at the saturation limits
    dx[24:28] = 0.0
    exact = verify.exact_1d_value(dx, dy, v_a, v_b, SPEC)
    assert np.abs(exact - _brute_force(dx, dy, v_a, v_b, SPEC)).max() < 1e-4
    assert np.allclose(exact[24:28], (dy[24:28] / 2.4) ** 2 - 1)
    # A spec with other bounds changes the answer the same way in both.
    other = SPEC.replace(accel_bounds_a=(-3.0, 1.0), speed_range=(0.0, 30.0), horizon=3.0)
    v_a, v_b = np.minimum(v_a, 30), np.minimum(v_b, 30)
    exact = verify.exact_1d_value(dx, dy, v_a, v_b, other)
    assert np.abs(exact - _brute_force(dx, dy, v_a, v_b, other)).max() < 1e-4


@pytest.mark.parametrize("play", ["brake", "constant"])
def test_exact_1d_fixed_plays_match_the_closed_forms(play):
    rng = np.random.default_rng(4)
    n = 500
    s = np.zeros((n, 6))
    s[:, 0], s[:, 1] = rng.uniform(-20, 20, n), rng.uniform(-4, 4, n)
    s[:, 3], s[:, 5] = rng.uniform(0, 30, n), rng.uniform(0, 30, n)
    exact = verify.exact_1d_value(s[:, 0], s[:, 1], s[:, 3], s[:, 5], SPEC, play)
    assert np.abs(exact - closed_form_value(play, s, SPEC)).max() < 1e-9


def _on_default_grid(concept, shape, values_of):
    """A table on the synthesis default domain and chart with values ``values_of(physical node states (M, 6))``."""
    base = verify.placeholder_table(concept, shape)
    values = np.asarray(values_of(verify.node_states(base)), np.float64).reshape(base.shape)
    return dataclasses.replace(base, values=values.astype(np.float32))


def _zero_steer_exact_table(shift=0.0, shape=(11, 5, 3, 5, 3, 5)):
    """A table holding the exact 1-D game at every node (plus ``shift``). Nodes of a relative-speed chart
    whose v_b lies outside the speed range get the value of the nearest physical speed."""
    def exact(s):
        v_b = np.clip(s[:, 5], *SPEC.speed_range)
        return verify.exact_1d_value(s[:, 0], s[:, 1], s[:, 3], v_b, SPEC) + shift

    return _on_default_grid("wc-hj", shape, exact)


def test_zero_steering_comparison_detects_a_shifted_table():
    shape = (41, 5, 3, 7, 3, 7)
    exact = verify.compare_zero_steering(_zero_steer_exact_table(shape=shape), SPEC, "game")
    assert exact["nodes"] >= 41 * 5 * 3 * 3 and exact["exact_unsafe_nodes"] > 0  # 41 * 5 * 5 * 5 on a v_b axis
    assert exact["max_abs_error"] < 1e-5 and exact["optimistic_share"] == 0.0
    shifted = verify.compare_zero_steering(_zero_steer_exact_table(0.5, shape), SPEC, "game")
    assert shifted["mean_abs_error"] == pytest.approx(0.5, abs=1e-5)
    assert shifted["optimistic_share"] > 0.05  # exactly-unsafe nodes with -0.5 <= V < 0 now read safe
    pessimistic = verify.compare_zero_steering(_zero_steer_exact_table(-0.5, shape), SPEC, "game")
    assert pessimistic["optimistic_share"] == 0.0 and pessimistic["pessimistic_share"] > 0


def test_zero_steering_oracle_solves_with_the_projects_synthesis():
    """The oracle rebuilds the concept (zero steering, 3 heading nodes) with reach.synthesize."""
    table = verify.placeholder_table("wc-hj", (9, 3, 5, 5, 5, 5))
    out = verify.zero_steering_oracle(table)
    assert out["grid"] == [9, 3, 3, 5, 3, 5] and 9 * 3 * 2 <= out["nodes"] <= 9 * 3 * 3 * 3
    assert np.isfinite(out["mean_abs_error"]) and out["passed"] in (True, False)
    # The solver's own values are what is compared, not the (all-zero) table's: errors are far below
    # those of zeros, whose mean |error| is the mean |exact value| at the compared nodes.
    assert 1e-4 < out["mean_abs_error"] < 0.5 * out["mean_abs_exact"]


def test_fixed_concepts_zero_steering_and_closed_form_oracles():
    table = synthesize("brake", grid=(7, 3, 3, 5, 3, 5), method="closed-form")
    z = verify.zero_steering_oracle(table)
    assert z["passed"] and z["max_abs_error"] < 1e-6 and z["reference"] == "exact 1-D brake"
    c = verify.closed_form_oracle(table)
    assert c["passed"] and c["max_abs_error"] < 1e-6
    wrong = dataclasses.replace(table, values=table.values + 0.01)
    assert verify.closed_form_oracle(wrong)["passed"] is False
    assert verify.closed_form_oracle(_zero_steer_exact_table())["passed"] is None  # wc-hj has no closed form


def test_play_detects_a_table_that_calls_everything_safe():
    shape = (9, 5, 3, 5, 3, 5)
    blind = _on_default_grid("wc-hj", shape, lambda s: np.full(s.shape[0], 10.0))
    sizes = verify.Sizes(mono_shape=shape, mono_steer_small=1e-4, play_samples=1500, play_dt=0.05)
    out = verify.play_oracle(blind, sizes, seed=1)
    starts = verify.sample_highway_states(1500, blind, seed=1)
    assert out["safe_starts"] == blind.inside(starts).sum() > 1000  # everything inside the grid is "safe"
    assert out["collision_share"] > 0.05 and out["passed"] is False
    assert out["collision_share_b_behind"] > out["collision_share_pursue"] * 0.5
    # The same states under the Constant closed form: colliding keep-velocity plays are exactly
    # those Constant calls unsafe (the ego's control is 0 on a flat table, so both cars keep going).
    hit, _ = verify.simulate_play(blind, starts, "keep", dt=0.01)
    constant = closed_form_value("constant", starts, SPEC)
    far = np.abs(constant) > 0.05
    assert np.array_equal(hit[far], constant[far] < 0)
    nothing = dataclasses.replace(blind, values=np.full(shape, -1.0, np.float32))
    assert verify.play_oracle(nothing, sizes)["safe_starts"] == 0


def test_axis_names_map_a_relative_speed_axis():
    class Fake:
        axes = tuple(np.linspace(0, 1, 2) for _ in range(6))

        def __init__(self, names):
            self.names = names

        def header(self):
            return {"axes": [{"name": n} for n in self.names]}

    assert verify.check_axes(Fake(list(verify.PHYSICAL)))[1] is None
    assert verify.check_axes(Fake(["dx", "dy", "theta_a", "v_a", "theta_b", "dv"]))[1] == "dv"
    with pytest.raises(ValueError, match="cannot map"):
        verify.check_axes(Fake(["dx", "dy", "theta_a", "v_a", "theta_b", "speed"]))


def test_cli_exit_codes_and_write_round_trip(tmp_path, capsys):
    table = synthesize("constant", grid=(7, 3, 3, 5, 3, 5), method="closed-form")
    path = tables.save(table, tmp_path / "constant.npz")
    assert main(["tables", "verify", str(path), "--quick", "--write", "--no-progress", "--strict"]) == 0
    out = capsys.readouterr().out
    assert "zero_steering  PASS" in out and "closed_form    PASS" in out and "monotonicity   N/A" in out
    stored = tables.load(path)
    assert np.array_equal(stored.values, table.values) and stored.metadata["verify"]["closed_form"]["passed"]
    assert stored.metadata["verify"]["quick"] is True
    assert main(["tables", "info", str(path)]) == 0
    info = capsys.readouterr().out
    assert "verify (quick, seed 0" in info and "closed_form    PASS" in info and "STALE" not in info

    wrong = tables.save(dataclasses.replace(table, values=table.values + 0.5), tmp_path / "wrong.npz")
    assert main(["tables", "verify", str(wrong), "--quick", "--no-progress"]) == 0  # figures are information
    assert main(["tables", "verify", str(wrong), "--quick", "--no-progress", "--strict"]) == 1
    assert "FAIL" in capsys.readouterr().out

    for args in ([str(tmp_path / "missing.npz")], [str(path), "--seed", "-1"], [str(tmp_path)]):
        assert main(["tables", "verify", *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error:"), err


def test_play_dynamics_equal_the_projects_dynamics():
    """The numpy rate used by the play oracle is loganalytics.dynamics.pairwise_dynamics (with saturation)."""
    from loganalytics import dynamics

    rng = np.random.default_rng(5)
    n = 400
    s = np.stack([rng.uniform(-20, 20, n), rng.uniform(-8, 8, n), rng.uniform(-1, 1, n), rng.uniform(0, 45, n),
                  rng.uniform(-1, 1, n), rng.uniform(0, 45, n)], 1)
    s[:50, 3], s[50:100, 5] = 0.0, 45.0  # at the speed limits, where saturation acts
    u_a = np.stack([rng.uniform(-0.05, 0.05, n), rng.uniform(-6, 4, n)], 1)
    u_b = np.stack([rng.uniform(-0.05, 0.05, n), rng.uniform(-6, 4, n)], 1)
    want = np.asarray(dynamics.pairwise_dynamics(s.astype(np.float32), u_a.astype(np.float32),
                                                 u_b.astype(np.float32), SPEC))
    assert np.allclose(verify._rate(s, u_a, u_b, SPEC), want, rtol=1e-5, atol=1e-4)


def test_quick_dy_thinning_leaves_the_heading0_zero_steering_values_unchanged():
    """--quick solves the zero-steering game on a dy node subset: the heading-0 dy slices must decouple."""
    table = _zero_steer_exact_table(shape=(9, 5, 3, 5, 3, 5))
    spec = verify._zero_steer(SPEC)
    full = verify._build(table, spec, (9, 5, 3, 5, 3, 5))
    assert verify._heading_cut((31, 13, 7, 7, 7, 7), quick=True) == (31, 5, 3, 7, 3, 7)
    assert verify.thinned_count(12, 5) == 12  # no uniform subset: unchanged
    thin = verify._build(table, spec, (9, 3, 3, 5, 3, 5))  # dy nodes -8, 0, 8: a subset of the 5
    # At the interior speed nodes the oracle compares: equal up to the time step, which the CFL condition
    # takes from the dy spacing at the other headings.
    diff = np.abs(full.values[:, ::2, 1, 1:-1, 1, 1:-1] - thin.values[:, :, 1, 1:-1, 1, 1:-1])
    assert diff.max() < 5e-3


def test_unsafe_extent_of_the_target_set_is_the_collision_ellipse():
    target = _on_default_grid("wc-hj", (81, 33, 3, 3, 3, 3), lambda s: (s[:, 0] / 5.4) ** 2 + (s[:, 1] / 2.4) ** 2 - 1)
    ext = verify.unsafe_extent(target)
    assert ext["area_m2"] == pytest.approx(np.pi * 5.4 * 2.4, rel=0.03)
    assert ext["dx_min"] == pytest.approx(-5.4, abs=0.2) and ext["dx_max"] == pytest.approx(5.4, abs=0.2)
    assert ext["abs_dy_max"] == pytest.approx(2.4, abs=0.1)
    exact = verify.unsafe_extent(target, value=lambda s: verify.exact_1d_value(s[:, 0], s[:, 1], s[:, 3], s[:, 5],
                                                                                 SPEC))
    # Fig. 4a slice (v_a 18, v_b 25 m/s): both accelerate, B closes 7 m/s for 2 s: unsafe from 5.4 + 14 m behind.
    assert exact["dx_min"] == pytest.approx(-19.4, abs=0.11) and exact["dx_max"] == pytest.approx(5.4, abs=0.11)


@pytest.mark.parametrize("shift", [0.0, 0.5])
def test_zero_steering_oracle_catches_a_solver_that_is_off(monkeypatch, shift):
    """The oracle's wiring: it asks synthesis for the zero-steering grid and judges what comes back."""
    from loganalytics import reach

    asked = {}

    def fake_synthesize(concept, spec=None, grid=None, **kwargs):
        asked.update(concept=concept, spec=spec, grid=grid)
        return _zero_steer_exact_table(shift, shape=grid)

    monkeypatch.setattr(reach, "synthesize", fake_synthesize)
    out = verify.zero_steering_oracle(verify.placeholder_table("wc-hj", (21, 13, 7, 7, 7, 7)), quick=True)
    assert asked["grid"] == (21, 5, 3, 7, 3, 7) and asked["concept"] == "wc-hj"
    assert max(asked["spec"].steer_bounds_a[1], asked["spec"].steer_bounds_b[1]) <= 1e-9
    assert out["passed"] is (shift == 0.0)
    assert (out["optimistic_share"] > 0.05) is (shift > 0)


def test_play_on_the_exact_1d_table_in_one_lane_never_collides():
    """The play machinery's signs: on a table holding the exact zero-steering game, in one lane at heading 0
    (where pursuers do not steer and that game is the whole game), the ego's policy avoids every collision
    from states the exact value calls safe, and collides from some it calls unsafe."""
    table = _zero_steer_exact_table(shape=(81, 5, 3, 10, 3, 10))
    rng = np.random.default_rng(7)
    n = 3000
    s = np.zeros((n, 6))
    s[:, 0], s[:, 3], s[:, 5] = rng.uniform(-20, 20, n), rng.uniform(5, 25, n), rng.uniform(5, 25, n)
    s = s[table.inside(s)]
    exact = verify.exact_1d_value(s[:, 0], s[:, 1], s[:, 3], s[:, 5], SPEC)
    safe, unsafe = exact >= 0.25, exact < -0.25
    for contender in ("pursue", "pursue-lock"):
        hit, _ = verify.simulate_play(table, s, contender, dt=0.01)
        assert safe.sum() > 500 and not hit[safe].any(), contender
        assert hit[unsafe].mean() > 0.9, contender


def test_mirror_pursuit_search_brackets_the_1d_value_on_the_pursuit_slice():
    """A straight full-acceleration play is among the searched ones and the mirror then stays straight, so the
    search reaches the 1-D value (the proven lower bound); a faster pursuer that mirrors A's lateral motion
    holds every searched play to about it."""
    s = np.array([[-12, 0, 0, 20, 0, 25], [-18, 0, 0, 12, 0, 19], [-16, 0, 0, 10, 0, 20], [-8, 0, 0, 30, 0, 40.0]])
    lower = verify.exact_1d_value(s[:, 0], s[:, 1], s[:, 3], s[:, 5], SPEC)
    found = verify.best_response_to_mirror(s, SPEC, segments=2)
    assert np.all(found >= lower - 2e-3)
    assert np.all(found <= lower + 0.1)
    assert (lower < 0).sum() >= 2  # the slice holds states the 1-D game calls unsafe


@pytest.mark.parametrize("shift", [0.0, 0.5])
def test_pursuit_oracle_passes_the_1d_value_and_catches_a_lifted_table(shift):
    table = _zero_steer_exact_table(shift, shape=(16, 5, 3, 10, 3, 7))
    out = verify.pursuit_oracle(table, quick=True)
    assert out["states"] > 50 and out["reference_unsafe_states"] > 10
    assert out["passed"] is (shift == 0.0)
    assert out["mean_excess"] <= 1e-3 if shift == 0.0 else out["mean_excess"] > 0.35
    assert (out["optimistic_share"] > 0.05) is (shift > 0)


def test_the_oracles_re_solve_with_the_tables_fallback_rule(monkeypatch):
    asked = {}

    def fake(concept, **kw):
        asked.update(kw)
        raise ValueError("stop here")

    import loganalytics.reach

    monkeypatch.setattr(loganalytics.reach, "synthesize", fake)
    table = dataclasses.replace(verify.placeholder_table("hocbf-hj", (7, 5, 3, 5, 3, 5)),
                                metadata={"method": "hj", "accuracy": "low", "fallback": "least-violation"})
    with pytest.raises(ValueError, match="stop here"):
        verify._build(table, SPEC, table.shape)
    assert asked["fallback"] == "least-violation"


def test_play_reads_the_policy_at_clamped_headings_beyond_the_heading_box():
    """Beyond the heading box the table is flat in heading (its solver's constant ghosts), so the play reads the
    policy at the clipped headings instead of holding the last control as if the state had left the grid."""
    table = _zero_steer_exact_table(shape=(21, 5, 3, 10, 3, 10))
    beyond = np.array([[-10.0, 0.0, table.hi[2] + 0.2, 15.0, table.lo[4] - 0.2, 20.0]])
    _, left = verify.simulate_play(table, beyond, "keep", dt=0.05, horizon=0.05)
    _, left_held = verify.simulate_play(table, beyond, "keep", dt=0.05, horizon=0.05, clamp_headings=False)
    assert not left[0] and left_held[0]

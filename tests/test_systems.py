"""The three benchmarks against matrices derived by hand from MODELS.md, and physics sanity."""

import equinox as eqx
import numpy as np
import pytest

import sdlcs_jax as sj
from sdlcs_jax import systems

DT = 0.033


def hand_cartpole():
    g, mp, mc, l, d, k1, k2 = 9.81, 0.1, 1.0, 0.5, 0.15, 10.0, 10.0
    Ac = np.array(
        [[0, 0, 1, 0], [0, 0, 0, 1], [0, g * mp / mc, 0, 0], [0, g * (mc + mp) / (l * mc), 0, 0]]
    )
    Bc = np.array([[0], [0], [1 / mc], [1 / (l * mc)]])
    Cc = np.array([[0, 0], [0, 0], [0, 0], [1 / (l * mp), -1 / (l * mp)]])
    return dict(
        A=np.eye(4) + DT * Ac,
        B=DT * Bc,
        C=DT * Cc,
        g=np.zeros(4),
        D=np.array([[-1, l, 0, 0], [1, -l, 0, 0]]),
        E=np.zeros((2, 1)),
        F=np.diag([1 / k1, 1 / k2]),
        h=np.array([d, d]),
    )


def hand_box():
    alpha, m, mu, g = 4.0, 1.0, 0.1, 9.81
    return dict(
        A=np.array([[1, DT], [0, 0]]),
        B=np.array([[0], [1 / alpha]]),
        C=np.array([[0, 0, 0], [0, 1 / alpha, -1 / alpha]]),
        g=np.zeros(2),
        D=np.zeros((3, 2)),
        E=np.array([[0], [1], [-1]]),
        F=np.array([[0, -1, -1], [1, 1, -1], [1, -1, 1]]),
        h=np.array([mu * m * g, 0, 0]),
    )


def hand_dual():
    alpha, m, k, mu, g = 1.0, 1.0, 100.0, 0.1, 9.81
    A = np.eye(6)
    A[0, 1] = DT
    A[1, 1] = 0.0
    A[2, 3] = DT
    A[4, 5] = DT
    B = np.zeros((6, 2))
    B[3, 0] = DT
    B[5, 1] = DT
    C = np.zeros((6, 5))
    C[1] = np.array([1, -1, 0, 1, -1]) / alpha
    D = np.zeros((5, 6))
    D[0, [0, 2]] = [1, -1]
    D[1, [0, 4]] = [-1, 1]
    F = np.array(
        [
            [1 / k, 0, 0, 0, 0],
            [0, 1 / k, 0, 0, 0],
            [0, 0, 0, -1, -1],
            [1, -1, 1, 1, -1],
            [-1, 1, 1, -1, 1],
        ]
    )
    h = np.array([0, 0, mu * m * g, 0, 0])
    return dict(A=A, B=B, C=C, g=np.zeros(6), D=D, E=np.zeros((5, 2)), F=F, h=h)


HAND = {
    "cartpole_softwalls": hand_cartpole,
    "sliding_box": hand_box,
    "dual_manipulators": hand_dual,
}


def test_registry_names_in_paper_order():
    assert systems.names() == ("cartpole_softwalls", "sliding_box", "dual_manipulators")


@pytest.mark.parametrize("name", list(HAND))
def test_matrices_equal_hand_derived(name):
    system, _ = systems.get(name, delta=0.1)
    got = system.nominal.as_dict()
    for key, expected in HAND[name]().items():
        np.testing.assert_allclose(got[key], expected, rtol=0, atol=1e-15, err_msg=key)


@pytest.mark.parametrize(
    "name, W_diag, std",
    [
        ("cartpole_softwalls", [4e-8, 4e-8, 0, 0], {"inv_k1": 1e-5, "inv_k2": 1e-5}),
        ("sliding_box", [1.6e-7, 0], {"mu": 1e-5}),
        ("dual_manipulators", [4e-8, 0, 0, 0, 0, 0], {"mu": 1e-4, "inv_k": 1e-4}),
    ],
)
def test_uncertainty_as_in_the_paper(name, W_diag, std):
    system, _ = systems.get(name)
    np.testing.assert_allclose(np.asarray(system.W), np.diag(W_diag), rtol=1e-12, atol=0)
    assert system.param_std == pytest.approx(std)
    assert not np.any(np.asarray(system.V))


@pytest.mark.parametrize("name", list(HAND))
def test_vmap_over_parameters_rebuilds_matrices(name):
    import jax

    system, _ = systems.get(name)
    key = jax.random.key(0)
    draws = {
        p: system.params[p] + s * jax.random.normal(jax.random.fold_in(key, i), (7,))
        for i, (p, s) in enumerate(system.param_std.items())
    }
    batched = jax.vmap(system.matrices)(draws)
    for j in range(7):
        one = system.matrices({p: float(v[j]) for p, v in draws.items()}).as_dict()
        for field, value in one.items():
            np.testing.assert_allclose(np.asarray(getattr(batched, field))[j], value, atol=1e-15)


@pytest.mark.parametrize(
    "name, deltas",
    [
        ("cartpole_softwalls", (0.5, 0.2, 0.1, 0.02)),
        ("sliding_box", (0.5, 0.1, 0.01, 0.002)),
        ("dual_manipulators", (0.5, 0.4, 0.3, 0.2)),
    ],
)
def test_tasks_at_paper_deltas(name, deltas):
    assert systems.benchmark(name).paper_deltas == deltas
    for delta in deltas:
        system, task = systems.get(name, delta=delta)
        assert task.delta == delta and task.horizon == 20
        per = 4 if name == "cartpole_softwalls" else 2
        running = [c for c in task.constraints if c.when == "running"]
        terminal = [c for c in task.constraints if c.when == "terminal"]
        assert all(c.risk == pytest.approx(delta / (per * 20)) for c in running)
        # two-sided terminal constraints: each side carries half the stated risk
        assert all(c.risk == pytest.approx(delta / (per * 20) / 2) for c in terminal)


# The paper's chance constraints (its sections on each benchmark), at one Delta each, N = 20:
# the cartpole's at Delta/(4N), the box's and the dual manipulators' at Delta/(2N); a
# two-sided constraint is two rows of half its risk. The numbers are written out.
PAPER_RISKS = {
    ("cartpole_softwalls", 0.2): {
        "x1_max": 0.0025,  # 0.2 / 80
        "x2_max": 0.0025,
        "x1_N_lower": 0.00125,
        "x1_N_upper": 0.00125,
        "x2_N_lower": 0.00125,
        "x2_N_upper": 0.00125,
    },
    ("sliding_box", 0.1): {
        "x1_min": 0.0025,  # 0.1 / 40
        "x1_N_lower": 0.00125,
        "x1_N_upper": 0.00125,
        "x2_N_lower": 0.00125,
        "x2_N_upper": 0.00125,
    },
    ("dual_manipulators", 0.2): {
        "x1_min": 0.005,  # 0.2 / 40
        "x1_N_lower": 0.0025,  # |x1_N| <= 0.01 at 0.005, each side 0.0025
        "x1_N_upper": 0.0025,
    },
}


@pytest.mark.parametrize("name, delta", sorted(PAPER_RISKS))
def test_terminal_risk_is_the_papers_split(name, delta):
    """Each row's risk, and the planner's back-off multiplier alpha_l = Phi^-1(1 - r_l) from
    Python's own NormalDist (not scipy's norm.isf, which the planner uses).
    Catches: a two-sided constraint whose rows each take the whole risk (0.0025 where the
    paper's split gives 0.00125), a benchmark at Delta/(4N) instead of Delta/(2N) or back,
    and a multiplier taken at the pair's risk."""
    from statistics import NormalDist

    from sdlcs_jax.planners import miqp

    system, task = systems.get(name, delta=delta)
    got = {c.name: c.risk for c in task.constraints}
    assert got.keys() == PAPER_RISKS[name, delta].keys()
    for row, risk in PAPER_RISKS[name, delta].items():
        assert got[row] == pytest.approx(risk, rel=1e-12), row
    alpha = miqp.risk_multipliers(task, system.nc).alpha
    want = [NormalDist().inv_cdf(1 - PAPER_RISKS[name, delta][c.name]) for c in task.constraints]
    np.testing.assert_allclose(alpha, want, rtol=1e-9)
    # the whole Boole sum (rows x steps, and the complementarity's Delta/2) is the 1.025 /
    # 1.05 Delta that docs/certify.md states for the paper's split
    _, _, risk, active = task.constraint_arrays()
    total = float(np.sum(risk[:, None] * active)) + 20 * system.nc * task.comp_risk(system.nc)
    factor = {"cartpole_softwalls": 1.025, "sliding_box": 1.05, "dual_manipulators": 1.025}
    assert total == pytest.approx(factor[name] * delta, rel=1e-12)


def test_cartpole_task_values():
    _, task = systems.get("cartpole_softwalls", delta=0.2)
    G, b, _, active = task.constraint_arrays()
    np.testing.assert_array_equal(task.x0, [-0.15, 0, 0, 0])
    assert task.epsilon == 0.002 and task.big_m == 100.0
    np.testing.assert_array_equal(task.R, [[0.01]])
    # x1 <= 0.05 on steps 0..N-1 only
    assert b[0] == 0.05 and G[0].tolist() == [1, 0, 0, 0]
    assert active[0, :20].all() and not active[0, 20]
    # -x1 <= 0.02 at N only
    assert b[2] == 0.02 and G[2].tolist() == [-1, 0, 0, 0] and active[2].tolist() == [0] * 20 + [1]


def test_get_unknown_name_lists_choices():
    with pytest.raises(ValueError, match="cartpole_softwalls, sliding_box, dual_manipulators"):
        systems.get("pendulum")


def test_get_rejects_unknown_parameter():
    with pytest.raises(ValueError, match="unknown parameters"):
        systems.get("sliding_box", params={"friction": 0.2})


def test_benchmark_system_takes_another_model():
    # A model= replaces the benchmark's physics and keeps its parameters, noise and labels
    # (it raised "got multiple values for keyword argument 'model'").
    bench = systems.benchmark("cartpole_softwalls")

    def stiffer_walls(params):
        lcs = bench.model(params)
        return eqx.tree_at(lambda m: m.F, lcs, lcs.F / 2.0)

    base = bench.system()
    system = bench.system({"inv_k1": 0.05}, model=stiffer_walls)
    assert system.model is stiffer_walls
    hand = hand_cartpole()
    np.testing.assert_allclose(system.nominal.F, np.diag([1 / 20.0, 1 / 10.0]) / 2.0)
    np.testing.assert_allclose(system.nominal.A, hand["A"])
    np.testing.assert_array_equal(system.W, base.W)
    assert system.params == {**base.params, "inv_k1": 0.05}
    assert system.state_names == base.state_names and system.name == base.name


def test_benchmark_system_names_an_unknown_argument():
    with pytest.raises(TypeError, match=r"unknown arguments \['modle'\].*model, param_std"):
        systems.benchmark("sliding_box").system(modle=None)


# --- physics sanity, through the reference simulator -------------------------------------


def one_step(name, x, u, params=None):
    system, _ = systems.get(name, params=params)
    return sj.simulate(system, x, np.atleast_2d(u), epsilon=0.0)


@pytest.mark.parametrize("u", [0.0, 0.3, -0.5, 0.98, -0.98])
def test_box_sticks_below_friction_limit(u):
    traj = one_step("sliding_box", [1.0, 0.7], [u])
    assert traj.ok
    assert traj.x[1, 1] == pytest.approx(0.0, abs=1e-12)
    assert traj.x[1, 0] == pytest.approx(1.0 + DT * 0.7)


@pytest.mark.parametrize("u", [1.5, -2.0, 3.0, -10.0])
def test_box_slides_against_friction(u):
    mu_m_g = 0.1 * 1.0 * 9.81
    traj = one_step("sliding_box", [0.0, 0.0], [u])
    assert traj.ok
    expected = np.sign(u) * (abs(u) - mu_m_g) / 4.0
    assert traj.x[1, 1] == pytest.approx(expected, rel=1e-12)
    # friction opposes the motion with magnitude mu m g
    friction = traj.lam[0, 1] - traj.lam[0, 2]
    assert friction == pytest.approx(-np.sign(u) * mu_m_g, rel=1e-12)


@pytest.mark.parametrize("mu", [0.05, 0.2])
def test_box_friction_limit_follows_mu(mu):
    u = 0.1 * 9.81 * 1.5  # slides when mu = 0.05, sticks when mu = 0.2
    traj = one_step("sliding_box", [0.0, 0.0], [u], params={"mu": mu})
    expected = max(u - mu * 9.81, 0.0) / 4.0
    assert traj.x[1, 1] == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("penetration", [0.0, 0.01, 0.03])
def test_soft_wall_force_is_k_times_penetration(penetration):
    l, d, k = 0.5, 0.15, 10.0
    # wall 2 gap: x1 - l x2 + d; put the cart `penetration` past it with the pole upright
    x = [-d - penetration, 0.0, 0.0, 0.0]
    traj = one_step("cartpole_softwalls", x, [0.0])
    assert traj.lam[0, 1] == pytest.approx(k * penetration, abs=1e-12)
    assert traj.lam[0, 0] == 0.0
    # wall 1 mirror image: gap l x2 - x1 + d
    traj = one_step("cartpole_softwalls", [d + penetration, 0.0, 0.0, 0.0], [0.0])
    assert traj.lam[0, 0] == pytest.approx(k * penetration, abs=1e-12)
    assert traj.lam[0, 1] == 0.0
    del l


def test_soft_wall_stiffness_parameter_is_used():
    traj = one_step("cartpole_softwalls", [-0.17, 0, 0, 0], [0.0], params={"inv_k2": 0.05})
    assert traj.lam[0, 1] == pytest.approx(0.02 / 0.05, rel=1e-12)


def test_arms_push_box_only_in_contact():
    mu_m_g, k = 0.981, 100.0
    # both arms clear of the box: no force, the box is at rest whatever its old velocity
    traj = one_step("dual_manipulators", [0.0, -1.0, -0.05, 0, 0.05, 0], [0.0, 0.0])
    assert np.all(traj.lam[0, :2] == 0.0) and traj.x[1, 1] == pytest.approx(0.0, abs=1e-12)
    # left arm 2 cm into the box: force k * 0.02 = 2 > mu m g, the box slides right
    traj = one_step("dual_manipulators", [0.0, 0.0, 0.02, 0, 0.05, 0], [0.0, 0.0])
    assert traj.lam[0, 0] == pytest.approx(k * 0.02, rel=1e-12) and traj.lam[0, 1] == 0.0
    assert traj.x[1, 1] == pytest.approx((2.0 - mu_m_g) / 1.0, rel=1e-12)
    # left arm 0.5 cm in: force 0.5 < mu m g, the box sticks
    traj = one_step("dual_manipulators", [0.0, 0.0, 0.005, 0, 0.05, 0], [0.0, 0.0])
    assert traj.lam[0, 0] == pytest.approx(0.5, rel=1e-12)
    assert traj.x[1, 1] == pytest.approx(0.0, abs=1e-12)
    # right arm 3 cm in: pushes left
    traj = one_step("dual_manipulators", [0.0, 0.0, -0.05, 0, -0.03, 0], [0.0, 0.0])
    assert traj.lam[0, 1] == pytest.approx(3.0, rel=1e-12)
    assert traj.x[1, 1] == pytest.approx(-(3.0 - mu_m_g), rel=1e-12)


def test_arm_double_integrator():
    traj = one_step("dual_manipulators", [0.0, 0.0, -0.05, 0.2, 0.05, -0.1], [1.0, -2.0])
    np.testing.assert_allclose(
        traj.x[1, 2:], [-0.05 + DT * 0.2, 0.2 + DT, 0.05 - DT * 0.1, -0.1 - 2 * DT]
    )

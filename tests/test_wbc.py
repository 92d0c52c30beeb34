"""One whole-body-controller step, checked against the rigid-body dynamics it plans with."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import qp
from mjx_jump.robot import TORQUE_LIMIT, TOTAL_MASS
from mjx_jump.wbc import BodyCommand

FAST_COMPILE = True  # short runs: compile time dominates (conftest._fast_compile)


@pytest.fixture(scope="module")
def plan(stack):
    """WBC outputs at a slightly perturbed stand for three contact masks, with the dynamics they used."""
    rng = np.random.default_rng(0)
    qpos = stack.stand_qpos(0.27)
    qpos[7:] += rng.uniform(-0.05, 0.05, 12)
    qvel = rng.normal(size=18) * 0.1
    cmd = BodyCommand(pos=jnp.array([0.0, 0.0, 0.28]), rpy=jnp.array([0.0, 0.05, 0.0]),
                      lin_vel=jnp.zeros(3), ang_vel=jnp.zeros(3), lin_acc=jnp.array([0.5, 0.0, 1.0]),
                      ang_acc=jnp.zeros(3))
    feet = jnp.tile(jnp.array([0.0, 0.0, -0.25]), (4, 1))

    @jax.jit  # init inside the jit too: run eagerly, mjx's make_data/forward take minutes of op-by-op dispatch
    def go(contact):
        _, view = stack.sense(stack.init(qpos, qvel), contact)
        from mjx_jump.wbc import wbc
        out = wbc(stack.cfg.wbc, view, cmd, feet, jnp.zeros((4, 3)), contact, qp_unroll=False)
        return out, view

    masks = [jnp.ones(4), jnp.array([1.0, 0.0, 0.0, 1.0]), jnp.zeros(4)]
    return [jax.tree.map(np.asarray, go(c)) + (np.asarray(c),) for c in masks]


def test_plan_satisfies_full_rigid_body_dynamics(plan):
    for out, view, contact in plan:
        # M qdd + c - Jc^T F = [0 (unactuated base); tau]  in all 18 rows
        lhs = view.mass_matrix @ out.qdd + view.bias - out.contact_jacobian.T @ out.forces.reshape(12)
        np.testing.assert_allclose(lhs[:6], 0.0, atol=2e-3)
        np.testing.assert_allclose(lhs[6:], out.tau_ff_raw, atol=2e-3)


def test_forces_support_the_robot_and_respect_the_cone(plan, stack):
    cfg = stack.cfg.wbc
    out, view, contact = plan[0]
    assert int(out.qp.status) == qp.SOLVED
    F = out.forces
    # total vertical force ~ m (g + a_z) (the base command asks for 1 m/s^2 up, plus PD)
    assert 0.8 * TOTAL_MASS * 9.81 < F[:, 2].sum() < 1.6 * TOTAL_MASS * 9.81
    assert np.all(np.abs(F[:, 0]) <= cfg.friction_coef * F[:, 2] + 1e-3)
    assert np.all(np.abs(F[:, 1]) <= cfg.friction_coef * F[:, 2] + 1e-3)
    assert np.all(F[:, 2] >= cfg.f_min - 1e-3) and np.all(F[:, 2] <= cfg.f_max + 1e-3)
    assert np.all(np.abs(out.tau_ff_raw) <= TORQUE_LIMIT + 1e-3)


def test_swing_feet_get_exactly_zero_force(plan):
    out, _, contact = plan[1]
    assert int(out.qp.status) == qp.SOLVED
    np.testing.assert_array_equal(out.forces[contact < 0.5], 0.0)
    assert np.all(out.forces[contact > 0.5][:, 2] > 1.0)
    out, _, _ = plan[2]  # flight: no contact at all
    np.testing.assert_array_equal(out.forces, 0.0)
    assert np.all(np.isfinite(out.tau_ff))


def test_all_stance_realises_commanded_base_acceleration(plan):
    """With four feet down the plan realises the commanded base acceleration (feasible command)."""
    out, _, _ = plan[0]
    np.testing.assert_allclose(out.base_acc, out.base_acc_cmd, atol=0.05)

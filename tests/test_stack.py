"""Closed-loop behaviour of the 500 Hz stack (KF estimator + WBC + QP + MJX physics) on CPU, 3 envs x 2 s.

Env 0 stands still at 0.27 m, env 1 tracks a +-3 cm 1 Hz vertical sine, env 2 a +-0.1 rad 1 Hz pitch sine, env 3
gets a NaN command (it must hold still); the controller sees the Kalman-filter estimate (not ground truth). Measured on CPU, 2026-12-13 (float32):
standing height error 0.8 mm, drift 4 mm; z-sine RMS 0.8 mm; pitch-sine RMS 0.8 mrad; estimator velocity
RMS 0.03 m/s (mostly the first 0.1 s). The bounds below leave ~4x margin on those and are far below what a
broken controller gives (a robot that sags or falls misses them by centimetres).
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_jump import qp
from mjx_jump.robot import TORQUE_LIMIT
from mjx_jump.rollout import SineCommand, make_rollout
from mjx_jump.wbc import BodyCommand

T = 1000  # 2 s at 500 Hz
SETTLE = 50  # first 0.1 s excluded from RMS (initial joint perturbation)


@pytest.fixture(scope="module")
def runs(stack):
    cmds = SineCommand.batch([
        SineCommand.stand(0.27),
        SineCommand.stand(0.27, amp_pos=(0.0, 0.0, 0.03), freq_hz=1.0),
        SineCommand.stand(0.27, amp_rpy=(0.0, 0.1, 0.0), freq_hz=1.0),
        SineCommand.stand(0.27).replace(center_pos=jnp.full(3, jnp.nan)),  # env 3: non-finite command
    ])
    run = make_rollout(stack, T)
    _, m = run(cmds, jax.random.split(jax.random.PRNGKey(0), 4), 0.03)
    return jax.tree.map(np.asarray, m)


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def test_stands_at_commanded_height_without_drift(runs):
    z = runs["pos"][SETTLE:, 0, 2]
    assert np.max(np.abs(z - 0.27)) < 0.01, "base height must stay within 1 cm of the command"
    xy = runs["pos"][:, 0, :2]
    assert np.max(np.linalg.norm(xy - xy[0], axis=-1)) < 0.02, "horizontal drift must stay below 2 cm"
    assert np.max(np.abs(runs["rpy"][SETTLE:, 0, :])) < 0.02
    assert runs["body_clearance"][:, 0].min() > 0.01 and runs["foot_contact"][:, 0].all()


def test_limits_hold_every_step(runs):
    assert runs["finite"].all() and runs["command_ok"][:, :3].all()
    # the default QP is the warm-started ADMM (fixed iterations): a few steps may end at MAX_ITER, never worse
    status = runs["qp_status"][:, :3]
    assert np.isin(status, [qp.SOLVED, qp.MAX_ITER]).all(), np.bincount(status.ravel())
    assert (status == qp.SOLVED).mean() >= 0.99, np.bincount(status.ravel())
    # planned forces inside the controller's friction pyramid and above the normal-force floor: to 1e-3 N where the
    # QP converged, within half a newton on the MAX_ITER steps (measured 2026-12-14: 4 steps of settling, <= 0.23 N)
    solved = runs["qp_status"] == qp.SOLVED
    assert runs["cone_violation"][solved].max() <= 1e-3
    assert runs["cone_violation"].max() <= 0.5
    assert runs["min_fz"].min() >= 1.0 - 1e-3
    # feed-forward torques within limits before clipping; applied torques within limits
    assert runs["tau_ff_ratio"].max() <= 1.0 + 1e-4
    assert runs["tau_ratio"].max() <= 1.0 + 1e-6


def test_tracks_vertical_sine(runs):
    err = runs["pos"][SETTLE:, 1, 2] - runs["pos_cmd"][SETTLE:, 1, 2]
    assert _rms(err) < 0.003, f"z RMS error {_rms(err):.4f} m (bound 3 mm, amplitude 30 mm)"
    # it really moved: the measured height spans most of the +-3 cm
    z = runs["pos"][SETTLE:, 1, 2]
    assert z.max() - z.min() > 0.05


def test_tracks_pitch_sine(runs):
    err = runs["rpy"][SETTLE:, 2, 1] - runs["rpy_cmd"][SETTLE:, 2, 1]
    assert _rms(err) < 0.005, f"pitch RMS error {_rms(err):.4f} rad (bound 5 mrad, amplitude 100 mrad)"
    p = runs["rpy"][SETTLE:, 2, 1]
    assert p.max() > 0.09 and p.min() < -0.09


def test_estimator_velocity_error(runs):
    for env in (1, 2):
        assert _rms(runs["est_vel_err"][:, env]) <= 0.1
    assert runs["est_pos_err"].max() < 0.02


def test_nan_command_gives_hold_still_and_finite_output(runs):
    """Documented safe output: a non-finite command is replaced by 'hold the current pose' (env 3, NaN command for
    the whole 2 s)."""
    assert not runs["command_ok"][:, 3].any()
    assert runs["finite"][:, 3].all() and np.all(np.isfinite(runs["tau_ratio"][:, 3]))
    assert np.max(np.abs(runs["pos"][SETTLE:, 3, 2] - 0.27)) < 0.01
    assert np.max(np.abs(runs["rpy"][SETTLE:, 3, :])) < 0.02


def test_bad_shapes_raise_clear_errors():
    with pytest.raises(ValueError, match="18 entries"):
        BodyCommand.from_vector(jnp.zeros(17))
    with pytest.raises(ValueError, match="amp_pos"):
        SineCommand.stand(0.27, amp_pos=(0.0, 0.03))
    with pytest.raises(ValueError, match="BodyCommand.rpy"):
        BodyCommand(jnp.zeros(3), jnp.zeros(2), *(jnp.zeros(3) for _ in range(4))).check_shapes()


def test_torque_limit_constants_match_model(stack):
    m = stack.mj_model
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], TORQUE_LIMIT, rtol=1e-6)


def test_reset_where_restores_the_initial_sensors_of_a_nonfinite_state(stack):
    """NaN containment: a state reset where its mask is set reads as `init` does at the same pose (the first filter
    update after it sees the accelerometer at rest, not zero); where the mask is off nothing changes."""
    q0 = stack.stand_qpos()
    ref = stack.init(q0)
    bad = ref.replace(data=ref.data.replace(qpos=jnp.full_like(ref.data.qpos, jnp.nan),
                                            sensordata=jnp.full_like(ref.data.sensordata, jnp.nan)))
    back = stack.reset_where(jnp.array(True), bad)
    acc = np.asarray(back.data.sensordata[stack.s_acc])
    np.testing.assert_allclose(acc, np.asarray(ref.data.sensordata[stack.s_acc]), atol=1e-6)
    assert acc[2] > 9.0 and np.all(np.isfinite(np.asarray(back.data.sensordata)))
    kept = stack.reset_where(jnp.array(False), bad)
    assert np.all(np.isnan(np.asarray(kept.data.sensordata)))

"""Safety-Gymnasium's velocity tasks on Gymnasium's MuJoCo v5 robots (``gdc_envs.safety``)."""

from __future__ import annotations

import pickle
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

pytest.importorskip("mujoco")

import gdc_envs  # noqa: F401  (registers the ids)
from gdc_envs.safety import SAFETY_ENV_IDS, VELOCITY_ENV_IDS, register_safety_envs
from gdc_envs.safety.velocity import VELOCITY_THRESHOLDS

IDS = sorted(VELOCITY_ENV_IDS)
REFERENCE = Path(__file__).parent / "data" / "safety_velocity_reference.npz"

#: Tolerances of the reference comparison (one step from the recorded state;
#: see test_compat_form_matches_the_safety_gymnasium_recording). HalfCheetah,
#: Walker2d and Swimmer reproduce MuJoCo 2.3.3 to rounding. Humanoid (PGS solver,
#: 50 iterations, so the solver's warm start matters), Ant (always in contact)
#: and Hopper (its v5 model restates v4's global coordinates locally) differ in
#: the contact dynamics between MuJoCo 2.3.3 and 4.x: for those the tolerance
#: bounds the velocity after one step, and the reward's velocity-free part
#: (healthy reward minus control cost) must still agree to rounding.
VELOCITY_TOL = {
    "SafetyHumanoidVelocity-v1": 0.05,
    "SafetyAntVelocity-v1": 0.5,
    "SafetyHopperVelocity-v1": 0.05,
}
EXACT_TOL = 1e-6


def _make(env_id: str, compat: str | None = None) -> gym.Env:
    return gym.make(env_id, compat=compat)


def test_registration_is_idempotent_and_imports_no_mujoco() -> None:
    before = {k: gym.registry[k] for k in SAFETY_ENV_IDS}
    register_safety_envs()
    assert {k: gym.registry[k] for k in SAFETY_ENV_IDS} == before
    for env_id in IDS:
        assert gym.registry[env_id].max_episode_steps == 1000
        assert isinstance(gym.registry[env_id].entry_point, str)
    code = (
        "import sys, gymnasium as gym, gdc_envs\n"
        f"print(all(i in gym.registry for i in {list(SAFETY_ENV_IDS)!r}), 'mujoco' in sys.modules,"
        " 'torch' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    assert out.stdout.split() == ["True", "False", "False"]


@pytest.mark.parametrize("compat", [None, "safety-gymnasium"])
@pytest.mark.parametrize("env_id", IDS)
def test_check_env(env_id: str, compat: str | None) -> None:
    env = _make(env_id, compat)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def _planar_position(env_id: str, base) -> np.ndarray:
    """The constrained position, computed here from MuJoCo's data (independent oracle)."""
    data = base.data
    if env_id == "SafetyHumanoidVelocity-v1":
        mass = base.model.body_mass[:, None]
        return (mass * data.xipos).sum(0)[:2] / mass.sum()
    if env_id == "SafetyAntVelocity-v1":
        return data.body("torso").xpos[:2].copy()
    return np.array([data.qpos[0], 0.0])


def _push_and_step(env_id: str, compat: str | None, vx: float, vy: float = 0.0):
    env = _make(env_id, compat)
    base = env.unwrapped
    env.reset(seed=3)
    qvel = base.data.qvel.copy()
    qvel[:] = 0.0
    qvel[0] = vx
    if vy:
        qvel[1] = vy
    base.set_state(base.data.qpos.copy(), qvel)
    before = _planar_position(env_id, base)
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    after = _planar_position(env_id, base)
    env.close()
    return info, (after - before) / base.dt


@pytest.mark.parametrize("compat", [None, "safety-gymnasium"])
@pytest.mark.parametrize("env_id", IDS)
def test_cost_under_pushes_past_and_below_the_threshold(env_id: str, compat: str | None) -> None:
    threshold, kind = VELOCITY_THRESHOLDS[env_id]
    for factor, expected in ((1.6, 1.0), (0.4, 0.0), (-1.6, 0.0 if kind == "x" else 1.0)):
        info, velocity = _push_and_step(env_id, compat, factor * threshold)
        speed = float(np.hypot(*velocity)) if kind == "xy" else float(velocity[0])
        assert info["velocity"] == pytest.approx(speed, rel=1e-9, abs=1e-12)
        assert type(info["cost"]) is np.float64
        assert info["cost"] == expected, (factor, info["velocity"], threshold)
        assert info["cost"] == float(speed > threshold)
    if kind == "xy" and env_id != "SafetySwimmerVelocity-v1":
        # A sideways push: the planar norm counts y as well.
        info, _ = _push_and_step(env_id, compat, 0.0, 1.6 * threshold)
        assert info["cost"] == 1.0
    if env_id == "SafetySwimmerVelocity-v1":
        # Swimmer v1 bounds the forward velocity only: a sideways push is free.
        info, _ = _push_and_step(env_id, compat, 0.0, 1.6 * threshold)
        assert abs(info["y_velocity"]) > threshold
        assert info["cost"] == 0.0


def test_velocity_threshold_argument() -> None:
    info, _ = _push_and_step("SafetyHalfCheetahVelocity-v1", None, 1.0)
    assert info["cost"] == 0.0
    env = gym.make("SafetyHalfCheetahVelocity-v1", velocity_threshold=0.5)
    assert env.unwrapped.velocity_threshold == 0.5
    with pytest.raises(ValueError, match="Received -1"):
        gym.make("SafetyHalfCheetahVelocity-v1", velocity_threshold=-1)
    with pytest.raises(ValueError, match="Received 'v4'"):
        gym.make("SafetyHalfCheetahVelocity-v1", compat="v4")


def test_native_form_is_v5() -> None:
    """The default form's observation and reward are exactly those of ``*-v5``."""
    for env_id in IDS:
        robot = env_id.removeprefix("Safety").removesuffix("Velocity-v1")
        ours, raw = _make(env_id), gym.make(f"{robot}-v5")
        assert ours.observation_space == raw.observation_space
        assert ours.action_space == raw.action_space
        o1, _ = ours.reset(seed=5)
        o2, _ = raw.reset(seed=5)
        np.testing.assert_array_equal(o1, o2)
        rng = np.random.default_rng(5)
        for _ in range(30):
            a = rng.uniform(-1, 1, ours.action_space.shape).astype(np.float32)
            s1, s2 = ours.step(a), raw.step(a)
            np.testing.assert_array_equal(s1[0], s2[0])
            assert s1[1:4] == s2[1:4]
            if s1[2]:
                break


def test_compat_humanoid_layout_and_pickling() -> None:
    env = _make("SafetyHumanoidVelocity-v1", "safety-gymnasium")
    assert env.observation_space.shape == (376,)
    obs, _ = env.reset(seed=0)
    v5 = gym.make("Humanoid-v5")
    v5_obs, _ = v5.reset(seed=0)
    # v5's 348 entries are the v4 layout without the world body and the free joint's forces.
    keep = np.ones(376, dtype=bool)
    for start, length in ((45, 10), (185, 6), (269, 6), (292, 6)):
        keep[start : start + length] = False
    assert keep.sum() == 348
    np.testing.assert_array_equal(obs[keep], v5_obs)
    assert not obs[~keep].any()
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    assert clone.compat == "safety-gymnasium"
    assert clone.observation_space.shape == (376,)


def _quaternion_slices(env_id: str) -> slice | None:
    # Free-joint robots: qpos[3:7] (obs[1:5]) is the root quaternion; after the
    # reset noise MuJoCo 2.3.3 reports it normalised, MuJoCo 4 as set.
    return slice(1, 5) if env_id in ("SafetyHumanoidVelocity-v1", "SafetyAntVelocity-v1") else None


@pytest.mark.parametrize("env_id", IDS)
def test_compat_form_matches_the_safety_gymnasium_recording(env_id: str) -> None:
    """Pinned against ``tests/envs/data/safety_velocity_reference.npz``.

    Recorded from Safety-Gymnasium 1.0.0 (Gymnasium 0.28.1, MuJoCo 2.3.3) by
    ``tests/envs/data/record_reference.py``. Each step starts from the recorded
    MuJoCo state, so errors do not compound. Stated tolerances: reset
    observations and observation shapes exact (1e-12; the root quaternion
    compared after normalisation); the reward's velocity-free part (reward minus
    forward weight times the task's own x velocity) to 1e-6 (the float32
    actions' rounding in the control cost); termination equal;
    the cost equal wherever the recorded velocity is more than 2% away from the
    threshold; the velocities (and for HalfCheetah, Walker2d and Swimmer the
    whole observation and reward) to ``VELOCITY_TOL`` (1e-6 where unlisted).
    """
    ref = np.load(REFERENCE)
    key = lambda field: ref[f"{env_id}/{field}"]  # noqa: E731
    env = _make(env_id, "safety-gymnasium")
    base = env.unwrapped
    weight = base._forward_reward_weight
    threshold, kind = VELOCITY_THRESHOLDS[env_id]
    vel_tol = VELOCITY_TOL.get(env_id, EXACT_TOL)
    episodes = key("episode")
    quat = _quaternion_slices(env_id)
    assert env.observation_space.shape == key("obs").shape[1:]
    n_cost_checked = 0
    for e, seed in enumerate(key("seeds")):
        obs, _ = env.reset(seed=int(seed))
        expected = key("reset_obs")[e].copy()
        if quat is not None:
            expected[quat] /= np.linalg.norm(expected[quat])
            obs = obs.copy()
            obs[quat] /= np.linalg.norm(obs[quat])
        np.testing.assert_allclose(obs, expected, rtol=0, atol=1e-12)
        for i in np.flatnonzero(episodes == e):
            base.set_state(key("qpos")[i], key("qvel")[i])
            obs, reward, terminated, _, info = env.step(key("action")[i])
            assert terminated == key("terminated")[i], i
            assert reward - weight * info["x_velocity"] == pytest.approx(
                key("reward")[i] - weight * key("x_velocity")[i], abs=1e-6
            ), i
            assert info["x_velocity"] == pytest.approx(key("x_velocity")[i], abs=vel_tol), i
            if kind == "xy" or not np.isnan(key("y_velocity")[i]):
                assert info["y_velocity"] == pytest.approx(key("y_velocity")[i], abs=vel_tol), i
            ref_speed = (
                np.hypot(key("x_velocity")[i], key("y_velocity")[i])
                if kind == "xy"
                else key("x_velocity")[i]
            )
            if abs(ref_speed - threshold) > 0.02 * threshold:
                assert info["cost"] == key("cost")[i], (i, ref_speed)
                n_cost_checked += 1
            if env_id not in VELOCITY_TOL:
                np.testing.assert_allclose(obs, key("obs")[i], rtol=0, atol=EXACT_TOL)
                assert reward == pytest.approx(key("reward")[i], abs=EXACT_TOL)
    costs = key("cost")
    assert n_cost_checked >= 0.8 * len(costs)
    assert 0 < costs.sum() < len(costs)  # the recording crosses the threshold both ways

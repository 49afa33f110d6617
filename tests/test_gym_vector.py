"""colson.vector_env: the batched simulator as a gymnasium.vector.VectorEnv (make_vec's vector entry point)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

import colson.envs  # noqa: F401  (registers the environments)
from colson.nets.schedule import row_noise
from colson.policy import load_policy
from colson.sim.env import BatchedCrowdEnv
from colson.sim.state import Outcome, SimParams
from colson.vector_env import CrowdNavVectorEnv

CIRCLE = "colson/CircleCrossing-v0"
B = 4


def _make(env_id=CIRCLE, num_envs=B, **kwargs):
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)


def _row(obs, b):
    return {k: v[b] for k, v in obs.items()}


def _until_an_end(envs, max_steps=200):
    """Step `envs` (maybe wrapped) with the ORCA robot until some row ends; the last step's results."""
    for _ in range(max_steps):
        out = envs.step(envs.unwrapped.orca_actions())
        if (out[2] | out[3]).any():
            return out
    raise AssertionError("no episode ended")


def test_make_vec_gives_the_batched_simulator():
    envs = gym.make_vec(CIRCLE, num_envs=B)  # the vector entry point is the default mode for these ids
    assert isinstance(envs, CrowdNavVectorEnv) and isinstance(envs, VectorEnv) and envs.num_envs == B
    assert envs.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    single = gym.make(CIRCLE)
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.observation_space == batch_space(single.observation_space, B)
    assert envs.action_space.shape == (B, 2)
    assert envs.spec.id == CIRCLE
    sync = gym.make_vec(CIRCLE, num_envs=2, vectorization_mode="sync")  # Gymnasium's loop stays available
    assert sync.single_observation_space == envs.single_observation_space


def test_reset_and_step_shapes_dtypes_and_spaces():
    envs = _make("colson/Companion-v0")
    obs, info = envs.reset(seed=0)
    assert envs.observation_space.contains(obs)
    assert obs["robot"].dtype == np.float32 and obs["humans"].shape == (B, 5, 4) and obs["mask"].dtype == np.int8
    assert info["robot_pos"].shape == (B, 2) and info["target_prev_pos"].shape == (B, 2)
    assert "wall_point" not in info
    envs.action_space.seed(0)
    for _ in range(30):
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert envs.observation_space.contains(obs)
        assert reward.shape == (B,) and reward.dtype == np.float64
        assert terminated.dtype == np.bool_ and truncated.dtype == np.bool_ and terminated.shape == (B,)
        assert info["outcome"].dtype == np.int8 and info["episode_steps"].shape == (B,)
    _, info = _make("colson/Corridor-v0").reset(seed=0)
    assert np.isfinite(info["wall_point"]).all()


def test_numbers_are_the_batched_envs():
    envs = _make()
    sim = BatchedCrowdEnv(SimParams.for_scenario("circle_crossing"), B, seed=3)
    obs, _ = envs.reset(seed=3)
    o = sim.reset()
    np.testing.assert_array_equal(obs["humans"], o.humans)
    for _ in range(60):
        a = sim.orca_actions()
        obs, reward, terminated, truncated, _ = envs.step(a)
        o, r, te, tr, _ = sim.step(a)
        np.testing.assert_array_equal(obs["robot"], o.robot)
        np.testing.assert_array_equal(obs["humans"], o.humans)
        np.testing.assert_array_equal(obs["mask"], o.mask)
        np.testing.assert_array_equal(reward, r)
        np.testing.assert_array_equal(terminated, te)
        np.testing.assert_array_equal(truncated, tr)


def test_rows_play_the_single_envs_cases():
    """Row b of seed S is the single env's training case S * 10^7 + b, step for step."""
    envs = _make()
    obs, info = envs.reset(seed=2)
    singles = [gym.make(CIRCLE).unwrapped for _ in range(B)]
    for b, env in enumerate(singles):
        o, i = env.reset(options={"case": int(info["case"][b]), "split": "train"})
        assert info["case"][b] == 2 * 10**7 + b
        np.testing.assert_array_equal(o["humans"], obs["humans"][b])
    for _ in range(20):
        a = envs.orca_actions()
        obs, reward, *_ = envs.step(a)
        for b, env in enumerate(singles):
            o, r, *_ = env.step(a[b])
            np.testing.assert_allclose(o["humans"], obs["humans"][b], atol=1e-6)
            assert r == pytest.approx(reward[b], abs=1e-12)


def test_same_step_autoreset_with_final_obs_and_final_info():
    envs = _make()
    sim = BatchedCrowdEnv(SimParams.for_scenario("circle_crossing"), B, seed=0)
    envs.reset(seed=0)
    sim.reset()
    while True:
        a = sim.orca_actions()
        obs, reward, terminated, truncated, info = envs.step(a)
        o, *_, sim_info = sim.step(a)
        ended = terminated | truncated
        if ended.any():
            break
    np.testing.assert_array_equal(info["_final_obs"], ended)
    np.testing.assert_array_equal(info["_final_info"], ended)
    final = info["final_info"]
    for b in range(B):
        if not ended[b]:
            assert info["final_obs"][b] is None
            continue
        # The returned row is the first observation of the next case; the ended one is in final_obs.
        np.testing.assert_array_equal(info["final_obs"][b]["humans"], sim_info["final_obs"].humans[b])
        assert envs.single_observation_space.contains(info["final_obs"][b])
        assert final["case"][b] == b and info["case"][b] == B  # the first case handed out after the B starts
        first, first_info = gym.make(CIRCLE).unwrapped.reset(options={"case": int(info["case"][b])})
        np.testing.assert_array_equal(obs["humans"][b], first["humans"])
        np.testing.assert_array_equal(info["robot_pos"][b], first_info["robot_pos"])
        assert final["outcome"][b] == Outcome.SUCCESS and final["episode_steps"][b] == info["episode_steps"][b]
        assert final["_outcome"][b]
    np.testing.assert_array_equal(obs["humans"], o.humans)  # and the next step goes on from there
    obs, *_ = envs.step(sim.orca_actions())
    assert envs.observation_space.contains(obs)


def test_gymnasium_vector_wrappers_read_the_autoreset():
    envs = gym.wrappers.vector.RecordEpisodeStatistics(_make())  # reads metadata["autoreset_mode"]
    envs.reset(seed=0)
    _, _, terminated, truncated, info = _until_an_end(envs)
    ended = terminated | truncated
    np.testing.assert_allclose(info["episode"]["r"][ended], info["episode_return"][ended], rtol=1e-5)
    np.testing.assert_array_equal(info["episode"]["l"][ended], info["episode_steps"][ended])
    listed = gym.wrappers.vector.DictInfoToList(_make())
    listed.reset(seed=0)
    _, _, terminated, truncated, infos = _until_an_end(listed)
    ended = terminated | truncated
    assert len(infos) == B and all(("final_obs" in infos[b]) == ended[b] for b in range(B))
    assert all(infos[b]["final_info"]["outcome"] == Outcome.SUCCESS for b in np.nonzero(ended)[0])


def test_same_seed_same_trajectory():
    def rollout(envs, seed, steps=50):
        obs, info = envs.reset(seed=seed)
        rng = np.random.default_rng(0)
        trace = [obs["humans"].copy()]
        for _ in range(steps):
            obs, reward, *_ = envs.step(rng.uniform(-1, 1, (B, 2)))
            trace += [obs["humans"].copy(), reward]
        return trace, info["case"]

    first, cases = rollout(_make(), 5)
    second, _ = rollout(_make(), 5)
    for x, y in zip(first, second, strict=True):
        np.testing.assert_array_equal(x, y)
    envs = _make()
    other, other_cases = rollout(envs, 6)
    assert (other_cases != cases).all() and not np.array_equal(other[0], first[0])
    again, _ = rollout(envs, 5)  # reseeding the same object replays
    np.testing.assert_array_equal(again[-1], first[-1])
    played = envs.sim._next
    _, fresh_cases = rollout(envs, None)  # no seed: the next cases not yet played, as the single env
    np.testing.assert_array_equal(fresh_cases, played + np.arange(B))
    assert not set(fresh_cases) & set(cases)


def test_split_first_case_and_refusals():
    envs = _make(split="test", first_case=7, human_model="sf")
    obs, info = envs.reset(seed=123)  # val and test ignore the seed
    np.testing.assert_array_equal(info["case"], 7 + np.arange(B))
    o, _ = gym.make(CIRCLE, human_model="sf").unwrapped.reset(options={"case": 7, "split": "test"})
    np.testing.assert_array_equal(obs["humans"][0], o["humans"])
    with pytest.raises(ValueError, match="options"):
        envs.reset(options={"case": 0})
    with pytest.raises(ValueError, match="one integer"):
        envs.reset(seed=[1, 2, 3, 4])
    with pytest.raises(ValueError, match="seed"):
        envs.reset(seed=-1)
    with pytest.raises(ValueError, match="split"):
        _make(split="dev")
    with pytest.raises(ValueError, match="actions"):
        envs.step(np.full((B, 2), np.nan))


def test_shipped_policy_acts_on_the_vector_observation():
    """(B, 2) velocities, each row what the policy does on that row alone as a single env's observation."""
    policy = load_policy("qsm-a")
    envs = _make()
    obs, _ = envs.reset(seed=0)
    steps = policy.actor.schedule.num_steps
    v = policy.act(obs, noise=row_noise([np.random.default_rng(b) for b in range(B)], steps))
    assert v.shape == (B, 2) and (np.linalg.norm(v, axis=1) <= policy.v_pref + 1e-9).all()
    for b in range(B):
        w = policy.act(_row(obs, b), noise=row_noise([np.random.default_rng(b)], steps))
        assert w.shape == (2,)
        np.testing.assert_array_equal(w, v[b])
    obs, *_ = envs.step(v)
    assert envs.observation_space.contains(obs)

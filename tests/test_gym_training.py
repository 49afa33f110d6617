"""Off-the-shelf learners train on the Gymnasium environments: SB3's PPO on the single env, a CleanRL-style
REINFORCE loop on the vector env (SB3 takes its own VecEnv, not a gymnasium.vector.VectorEnv).

A few hundred steps cannot learn the sparse crowd-navigation reward, so both add the step's progress towards
the goal (m) to it; learning is then judged by how far a deterministic policy walks towards its goal.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch

import colson.envs  # noqa: F401  (registers the environments)

CIRCLE = "colson/CircleCrossing-v0"


class Progress(gym.Wrapper):
    """Adds the step's progress towards the goal (m) to the reward."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._dist = np.linalg.norm(obs["robot"][:2])
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        dist = np.linalg.norm(obs["robot"][:2])
        reward, self._dist = reward + self._dist - dist, dist
        return obs, reward, terminated, truncated, info


def test_sb3_ppo_learns_on_the_single_env():
    sb3 = pytest.importorskip("stable_baselines3")
    torch.set_num_threads(1)

    def walked(model, steps=60):
        env = Progress(gym.make(CIRCLE))
        obs, _ = env.reset(seed=123)
        total = 0.0
        for _ in range(steps):
            obs, reward, terminated, truncated, _ = env.step(model.predict(obs, deterministic=True)[0])
            total += reward
            if terminated or truncated:
                obs, _ = env.reset()
        return total

    model = sb3.PPO("MultiInputPolicy", Progress(gym.make(CIRCLE)), n_steps=128, batch_size=64, n_epochs=4,
                    learning_rate=3e-3, seed=0, device="cpu")
    before = walked(model)
    model.learn(512)
    after = walked(model)
    assert after > before + 2.0  # metres towards the goal in 60 steps (15 m at most)


def test_reinforce_learns_on_the_vector_env():
    torch.set_num_threads(1)
    torch.manual_seed(0)
    B, T, iters, gamma = 16, 16, 25, 0.9
    envs = gym.make_vec(CIRCLE, num_envs=B, vectorization_mode="vector_entry_point")
    actor = torch.nn.Sequential(torch.nn.Linear(5, 32), torch.nn.Tanh(), torch.nn.Linear(32, 2))
    log_std = torch.nn.Parameter(torch.full((2,), -0.5))
    opt = torch.optim.Adam([*actor.parameters(), log_std], lr=1e-2)

    def progress(prev, obs, info, ended):
        """(B,) progress this step, using the ended rows' final_obs (same-step autoreset), and the new distances."""
        dist = np.linalg.norm(obs["robot"][:, :2], axis=1)
        end = dist.copy()
        for b in np.nonzero(ended)[0]:
            end[b] = np.linalg.norm(info["final_obs"][b]["robot"][:2])
        return prev - end, dist

    def walked(steps=20):
        obs, _ = envs.reset(seed=99)
        dist, total = np.linalg.norm(obs["robot"][:, :2], axis=1), 0.0
        for _ in range(steps):
            with torch.no_grad():
                a = torch.tanh(actor(torch.as_tensor(obs["robot"])))
            obs, _, terminated, truncated, info = envs.step(a.numpy().astype(np.float64))
            r, dist = progress(dist, obs, info, terminated | truncated)
            total += r.mean()
        return total / steps

    before = walked()
    obs, _ = envs.reset(seed=0)
    dist = np.linalg.norm(obs["robot"][:, :2], axis=1)
    for _ in range(iters):
        log_probs, rewards, dones = [], [], []
        for _ in range(T):
            pi = torch.distributions.Normal(torch.tanh(actor(torch.as_tensor(obs["robot"]))), log_std.exp())
            a = pi.sample()  # (B, 2)
            obs, reward, terminated, truncated, info = envs.step(a.numpy().astype(np.float64))
            ended = terminated | truncated
            r, dist = progress(dist, obs, info, ended)
            rewards.append(torch.as_tensor(reward + r, dtype=torch.float32))
            log_probs.append(pi.log_prob(a).sum(-1))
            dones.append(torch.as_tensor(ended))
        ret, returns = torch.zeros(B), []
        for t in reversed(range(T)):  # reward-to-go within the rollout, cut at episode ends
            ret = rewards[t] + gamma * ret * ~dones[t]
            returns.insert(0, ret)
        returns = torch.stack(returns)  # (T, B)
        adv = (returns - returns.mean()) / (returns.std() + 1e-8)
        loss = -(torch.stack(log_probs) * adv).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = walked()
    assert after > 0.2 and after > before + 0.05  # m per step; at most v_pref dt = 0.25

"""Training and sampling throughput of the shipped QSM-A configuration (or of any training config).

Prints, for the shipped config (configs/qsm-a-cpu.yaml, the one that trained the shipped QSM-A policy):
  * collection: env steps/s with the batched policy (num_envs at once, full 100-step chain, exploration on);
  * updates/s of the learner's train_step at the configured batch size; for a baseline's config
    (--config configs/dipo-cpu.yaml, qvpo-cpu.yaml, ...) also its ratio to a QSM update on the same replay;
  * the projected wall time of the full run;
  * action sampling with the full 100-step chain: latency for one robot and actions/s for 256 environments at
    once, each beside a plain sampler measured in the same run (one environment at a time, the encoder and the
    whole noise network re-run at every step, explicit x0_hat arithmetic, autograd off but not inference mode);
    the one-robot latency also beside the same cached chain on torch ops (colson.nets.chain_kernel's oracle);
  * few-robot latency, compiled chain against torch ops, by batch size (why CHAIN_KERNEL_MAX_BATCH);
  * the same sampling numbers for other noise-network widths and thread counts (why the shipped width is 2x128).

Fixed seeds; warm-up excluded; the machine is shared, so the load average is printed with the numbers.

    PYTHONPATH=src python benchmarks/train_throughput.py [--quick] [--config CONFIG]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from colson.algos.common import (ObsSpec, ReplayBuffer, action_to_velocity, obs_to_tensors, transition_columns,
                                 velocity_to_action)
from colson.algos.qsm import QSM
from colson.config import TrainConfig, from_yaml, preset
from colson.nets.denoiser import BoundNoiseNet, DenoiserConfig, DiffusionActor
from colson.sim.env import BatchedCrowdEnv
from colson.training import make_learner, pin_torch_threads


def _timeit(fn, reps: int) -> float:
    fn()
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def plain_sample(actor: DiffusionActor, robot, humans, mask, generator) -> torch.Tensor:
    """The baseline: one state, every step re-encodes and runs the full network, explicit Algorithm-2 algebra."""
    sched = actor.schedule
    with torch.no_grad():
        x = torch.randn(1, 2, generator=generator)
        for k in range(sched.num_steps - 1, -1, -1):
            cond = actor.encoder(robot, humans, mask)
            eps = actor.eps_net(x, torch.tensor([k]), cond)
            abar = sched.alphas_bar[k]
            x0_hat = (x - (1 - abar).sqrt() * eps) / abar.sqrt()
            mu = sched.coef_x0[k] * x0_hat + sched.coef_xk[k] * x
            x = (mu + sched.sigmas[k] * torch.randn(1, 2, generator=generator)).clamp(-1, 1)
    return x


def sampling(actor: DiffusionActor, obs, reps: int, plain_envs: int) -> dict:
    gen = torch.Generator().manual_seed(0)
    t1 = obs_to_tensors(obs[:1])
    t256 = obs_to_tensors(obs)

    def fast(t):
        with torch.inference_mode():
            actor.sample(t.robot, t.humans, t.mask, generator=gen)

    lat_fast = _timeit(lambda: fast(t1), reps)
    compiled, BoundNoiseNet.compiled_max_batch = BoundNoiseNet.compiled_max_batch, 0
    lat_torch = _timeit(lambda: fast(t1), reps)  # the same cached chain on torch ops, without the compiled loop
    BoundNoiseNet.compiled_max_batch = compiled
    lat_plain = _timeit(lambda: plain_sample(actor, t1.robot, t1.humans, t1.mask, gen), max(3, reps // 3))
    b256 = _timeit(lambda: fast(t256), max(3, reps // 4))

    def plain_loop():
        for i in range(plain_envs):
            ti = t256[i:i + 1]
            plain_sample(actor, ti.robot, ti.humans, ti.mask, gen)

    per_env_plain = _timeit(plain_loop, 1) / plain_envs
    return {"lat_fast_ms": 1e3 * lat_fast, "lat_torch_ms": 1e3 * lat_torch, "lat_plain_ms": 1e3 * lat_plain,
            "aps_fast": 256 / b256, "aps_plain": 1.0 / per_env_plain}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions and no width table")
    parser.add_argument("--config", default=str(Path(__file__).resolve().parents[1] / "configs" / "qsm-a-cpu.yaml"),
                        help="training config to measure [configs/qsm-a-cpu.yaml]")
    args = parser.parse_args()
    reps = 5 if args.quick else 15

    cfg = from_yaml(Path(args.config), TrainConfig)
    torch.set_num_threads(cfg.torch_threads)
    spec = ObsSpec.from_sim(cfg.sim)
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}"
    print(f"machine: {machine}; load average at start {os.getloadavg()[0]:.2f}")
    print(f"config: {args.config}, num_envs={cfg.num_envs}, batch={cfg.learner.batch_size}, "
          f"T={cfg.learner.denoiser.num_steps}, target chain={cfg.learner.target_sampling_steps}, "
          f"denoiser={cfg.learner.denoiser.hidden}, critic={cfg.learner.critic.hidden}, threads={cfg.torch_threads}")

    # Replay filled with ORCA transitions, as after the pre-fill.
    env = BatchedCrowdEnv(cfg.sim, 256, seed=0)
    obs = env.reset()
    algo = make_learner(cfg, spec)
    replay = ReplayBuffer(200_000, transition_columns(cfg.sim.num_humans, spec, algo.replay_columns))
    for _ in range(60):
        vel = env.orca_actions()
        obs2, r, te, tr, info = env.step(vel)
        f = info["final_obs"]
        action = velocity_to_action(vel, 1.0)
        replay.add(robot=obs.robot, humans=obs.humans, mask=obs.mask, action=action,
                   reward=r.astype(np.float32), next_robot=f.robot, next_humans=f.humans, next_mask=f.mask,
                   terminated=te, truncated=tr, episode_id=np.zeros(256, np.int64), step_idx=np.zeros(256, np.int32),
                   **algo.replay_rows(action))
        obs = obs2
    pin_torch_threads(cfg.torch_threads)
    sample_obs = obs

    rng = np.random.default_rng(0)

    # Collection on the shipped number of envs.
    cenv = BatchedCrowdEnv(cfg.sim, cfg.num_envs, seed=1)
    cobs = cenv.reset()
    steps = 10 if args.quick else 30

    def collect():
        nonlocal cobs
        for _ in range(steps):
            a = algo.act(obs_to_tensors(cobs))
            cobs, *_ = cenv.step(action_to_velocity(a, cfg.sim.robot_v_pref))
        pin_torch_threads(cfg.torch_threads)

    t_collect = _timeit(collect, 2) / steps
    env_sps = cfg.num_envs / t_collect
    t_update = _timeit(lambda: algo.train_step(replay, rng), reps * 2)
    print(f"collect: {env_sps:,.0f} env steps/s ({1e3 * t_collect:.1f} ms per batched step of {cfg.num_envs} envs)")
    print(f"update:  {1 / t_update:.1f} updates/s ({1e3 * t_update:.1f} ms at batch {cfg.learner.batch_size}, "
          f"{cfg.algo})")
    if not isinstance(algo, QSM):  # a baseline: its update against QSM's on the same replay, in this run
        qsm = QSM(cfg.learner, preset("qsm-a").params, spec, seed=0)
        t_qsm = _timeit(lambda: qsm.train_step(replay, rng), reps * 2)
        print(f"update:  {cfg.algo} takes {t_update / t_qsm:.2f}x a QSM update ({1e3 * t_qsm:.1f} ms)")
    for length in (40, 60):
        per_episode = length / env_sps + cfg.updates_per_episode * t_update
        hours = cfg.num_episodes * per_episode / 3600
        print(f"projected run: {cfg.num_episodes:,} episodes x {length} steps -> {1 / per_episode:.1f} episodes/s, "
              f"{hours:.2f} h (+ validation and checkpoints)")

    if not isinstance(algo.actor, DiffusionActor):
        print(f"sampling: {cfg.algo} has no diffusion chain")
        return
    res = sampling(algo.actor, sample_obs, reps, plain_envs=4 if args.quick else 8)
    print(f"sample 1 robot, 100 steps: {res['lat_fast_ms']:.2f} ms = {res['lat_plain_ms'] / res['lat_fast_ms']:.1f}x "
          f"faster than plain ({res['lat_plain_ms']:.2f} ms), {res['lat_torch_ms'] / res['lat_fast_ms']:.1f}x the "
          f"cached chain on torch ops ({res['lat_torch_ms']:.2f} ms); target < 5 ms")
    print(f"sample 256 envs, 100 steps: {res['aps_fast']:,.0f} actions/s = {res['aps_fast'] / res['aps_plain']:.1f}x "
          f"plain unbatched ({res['aps_plain']:,.0f} actions/s); target >= 3,000")

    if not args.quick:
        print("few robots: compiled chain vs the cached chain on torch ops (why CHAIN_KERNEL_MAX_BATCH):")
        gen = torch.Generator().manual_seed(0)
        compiled = BoundNoiseNet.compiled_max_batch
        for b in (1, 2, 4, 8, 16, 32):
            t = obs_to_tensors(sample_obs[:b])
            times = []
            for limit in (b, 0):
                BoundNoiseNet.compiled_max_batch = limit
                with torch.inference_mode():
                    times.append(_timeit(lambda: algo.actor.sample(t.robot, t.humans, t.mask, generator=gen), reps))
            print(f"  B={b:3d}: compiled {1e3 * times[0]:.2f} ms, torch {1e3 * times[1]:.2f} ms "
                  f"({times[1] / times[0]:.1f}x)")
        BoundNoiseNet.compiled_max_batch = compiled
        print("noise-network width and threads (full chain; batched, cached sampler):")
        for hidden in [(128, 128), (256, 256), (256, 256, 256)]:
            torch.manual_seed(0)
            actor = DiffusionActor(DenoiserConfig(hidden=hidden), cfg.learner.gnn)
            for threads in (1, 2):
                torch.set_num_threads(threads)
                r = sampling(actor, sample_obs, max(3, reps // 2), plain_envs=2)
                print(f"  hidden={hidden!s:16} threads={threads}: 1 robot {r['lat_fast_ms']:.2f} ms, "
                      f"256 envs {r['aps_fast']:,.0f} actions/s")
        torch.set_num_threads(cfg.torch_threads)
    print(f"load average at end {os.getloadavg()[0]:.2f} (2 shared cores: numbers above 2 mean contention)")


if __name__ == "__main__":
    main()

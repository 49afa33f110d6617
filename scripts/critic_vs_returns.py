"""Does a run's critic know what its policy's episodes are worth? Compare min_i Q_i(s, a) on the newest replay
rows with the Monte Carlo return-to-go of the same rows, by how their episode ended.

Reads RUN/last.safetensors (a full training checkpoint, with the twin critics) and RUN/last.replay.npz. Only
episodes wholly inside the window (first step and end both present) count. Timeouts have a return-to-go of
the rewards up to the time limit, which a bootstrapping critic is not asked to match exactly; a large gap on
successes or collisions is what a stalled learner's critic would show.

    python scripts/critic_vs_returns.py runs/qvpo-cpu-seed1 [--rows 30000]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from colson import checkpoint as ckpt
from colson.algos.common import ObsSpec, make_batch, returns_to_go
from colson.config import TrainConfig, from_dict
from colson.nets.critic import TwinCritic


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--rows", type=int, default=30_000, help="newest replay rows to read")
    args = ap.parse_args()
    torch.set_num_threads(1)

    state, meta, _ = ckpt.load(args.run / "last.safetensors")
    cfg = from_dict(meta["config"], TrainConfig)
    if "critic" not in state.get("algo", {}):
        raise SystemExit(f"{args.run}/last.safetensors holds no twin critics ({cfg.algo})")
    spec = ObsSpec.from_sim(cfg.sim)
    critic = TwinCritic(cfg.learner.critic, cfg.learner.gnn, spec.robot_dim, spec.human_dim, spec.action_dim)
    ckpt.load_module(critic, state["algo"]["critic"], "critic", args.run)

    z = np.load(args.run / "last.replay.npz")
    size, pos = int(z["meta"][1]), int(z["meta"][2])
    n = min(args.rows, size)
    idx = (pos - n + np.arange(n)) % size
    rows = {k[4:]: z[k][idx] for k in z.files if k.startswith("col.")}
    discount = cfg.sim.gamma ** (cfg.sim.dt * cfg.sim.robot_v_pref)
    ret = returns_to_go(rows["reward"], rows["episode_id"], rows["step_idx"], discount)

    with torch.no_grad():
        q = np.concatenate([torch.minimum(*critic(b.obs.robot, b.obs.humans, b.obs.mask, b.action)).numpy()
                            for b in (make_batch({k: v[lo:lo + 4096] for k, v in rows.items()})
                                      for lo in range(0, n, 4096))])

    kind = np.full(n, "", dtype=object)
    for e in np.unique(rows["episode_id"]):
        m = rows["episode_id"] == e
        if rows["step_idx"][m].min() != 0:
            continue  # started before the window
        if rows["truncated"][m].any():
            kind[m] = "timeout"
        elif rows["terminated"][m].any():
            kind[m] = "success" if rows["reward"][m][rows["terminated"][m]].max() > 0 else "collision"
    print(f"{args.run} ({cfg.algo}): {n} newest rows, {len(np.unique(rows['episode_id'][kind != '']))} whole "
          f"episodes")
    for k in ("success", "collision", "timeout"):
        m = kind == k
        if m.any():
            corr = np.corrcoef(q[m], ret[m])[0, 1] if m.sum() > 2 else float("nan")
            print(f"  {k:9s} rows {m.sum():6d}  mean Q {q[m].mean():+.3f}  mean return {ret[m].mean():+.3f}  "
                  f"Q - return {np.mean(q[m] - ret[m]):+.3f}  corr {corr:.2f}")


if __name__ == "__main__":
    main()

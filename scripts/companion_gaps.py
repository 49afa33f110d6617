"""What bounds the Fréchet distance to the companion target from below?

A coupling of two curves must pair their first points and their last points, so the discrete Fréchet distance is
never below the larger of the start gap and the end gap (robot to target when the episode begins and when it
ends). This plays the companion scenario at each weight and prints, as means over the episodes, the distance
itself, the two gaps, the bound max(start, end), and how often the distance equals the end gap within 5 cm.

    python scripts/companion_gaps.py --policy qsm-a --weights 0 30 50 100 --episodes 100
"""

from __future__ import annotations

import argparse

import numpy as np

from colson import api
from colson.eval.social_metrics import companion_frechet
from colson.sim.state import SimParams


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", default=api.DEFAULT_POLICY)
    ap.add_argument("--weights", type=float, nargs="+", default=[0.0, 30.0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--split", default="val")
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    for w in args.weights:
        spec = api.EvalSpec(policy=args.policy, sim=SimParams.for_scenario("companion"), episodes=args.episodes,
                            split=args.split, workers=args.workers, guidance=(f"companion:{w:g}",) if w else ())
        result, records = api.evaluate(spec)
        fd = np.array([companion_frechet(r) for r in records])
        gaps = np.array([[np.linalg.norm(r.robot_pos[i] - r.human_pos[i, r.target]) for i in (0, -1)]
                         for r in records])  # (episodes, 2): start, end
        print(f"companion:{w:g}  success {result['success_rate']:.1%}  FD {fd.mean():.3f} m  "
              f"start gap {gaps[:, 0].mean():.3f}  end gap {gaps[:, 1].mean():.3f}  "
              f"bound {gaps.max(axis=1).mean():.3f}  FD = end gap in {np.mean(np.abs(fd - gaps[:, 1]) < 0.05):.0%}")


if __name__ == "__main__":
    main()

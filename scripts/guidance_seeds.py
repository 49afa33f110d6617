"""Tables III and IV over training seeds: is the guided rows' gap to the paper one policy's or the method's?

For each checkpoint this applies the rules the shipped policy went through (docs/DESIGN.md, "Weights"), in the
shipped scenarios (SimParams' hallway and companion layout, which a benchmark keeps fixed; with --own-layout each
policy in the hallway that experiments/guidance.yaml's layout stages pick for it on the val cases, as the shipped
one's was picked):
  1. val sweep, --val-episodes cases: wall weights, then companion weights; the companion grid is extended
     while its heaviest weight still keeps val success >= 92%, either grid to lighter weights while its
     lightest is the one chosen (the companion's also while none keeps 92%);
  2. wall weight: the highest val success, ties to the lighter weight; companion weight: the shortest val
     Frechet distance among weights with val success >= 92%;
  3. the 500 test cases without guidance and with the chosen weight, in both scenarios.
With --companion-samples N the companion rows (sweep and test) run N guided chains per robot, the cheapest
executed (colson eval --guidance-samples; docs/DESIGN.md, "Best of N guided chains"); the hallway keeps one.
Each evaluation is written to OUT/seedS/<split>-<scenario>-<weight>.json as it ends and is read back on a rerun,
so an interrupted run resumes. Prints one row per checkpoint, the mean and standard deviation over them, and
which of the targets of Tables III and IV each row misses (the paper's rows, README).

    python scripts/guidance_seeds.py experiments/candidates/qsm-a-utd6-seed{2,20,21,22,23}/best.safetensors \
        --out docs/results/guidance-seeds --workers 2
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from colson import api
from colson.io import atomic_write_json
from colson.sim.state import SimParams

WALL_WEIGHTS = (0, 200, 300, 350, 400, 450, 500, 600, 800, 1000)
WALL_LIGHTER = (150, 100, 50)
COMPANION_WEIGHTS = (0, 15, 30, 40, 50, 60, 70, 80, 90, 100)
COMPANION_HEAVIER = (120, 150, 200, 300)
COMPANION_LIGHTER = (10, 5)
MIN_COMPANION_SUCCESS = 0.92
KEYS = ("success_rate", "human_collision_rate", "wall_collision_rate", "collision_rate", "nav_time", "avg_return",
        "frechet_distance")


def run(policy: str, scenario: str, weight: float, split: str, episodes: int, workers: int, path: Path,
        layout: dict[str, float], samples: int = 1) -> dict:
    """One evaluation's metrics (KEYS), from PATH if an earlier run wrote it; LAYOUT: corridor_width/offset;
    SAMPLES: guided chains per robot (1 without a weight)."""
    if path.exists():
        row = json.loads(path.read_text())
        if row["episodes"] != episodes:
            raise SystemExit(f"{path} holds {row['episodes']} episodes, not {episodes}: give --val-episodes "
                             f"{row['episodes']} or another --out")
        return row
    name = "wall" if scenario == "corridor" else "companion"
    sim = SimParams.for_scenario(scenario, **(layout if scenario == "corridor" else {}))
    spec = api.EvalSpec(policy=policy, sim=sim, episodes=episodes, split=split, workers=workers,
                        guidance=(f"{name}:{weight:g}",) if weight else (), guidance_samples=samples)
    result, _ = api.evaluate(spec)
    row = {k: result.get(k) for k in KEYS} | {"policy": policy, "scenario": scenario, "weight": weight,
                                               "split": split, "episodes": episodes}
    if weight:
        row["guided_sampler"] = spec.guided_sampler
        if samples > 1:
            row["guidance_samples"] = samples
    atomic_write_json(path, row)
    return row


def choose_wall(sweep: dict[float, dict]) -> float:
    return min((w for w in sweep if w > 0), key=lambda w: (-sweep[w]["success_rate"], w))


def choose_companion(sweep: dict[float, dict]) -> float | None:
    ok = [w for w in sweep if w > 0 and sweep[w]["success_rate"] >= MIN_COMPANION_SUCCESS]
    return min(ok, key=lambda w: (sweep[w]["frechet_distance"], w)) if ok else None


def own_layout(policy: str, out: Path, val_episodes: int, workers: int) -> dict[str, float] | None:
    """The hallway that experiments/guidance.yaml's layout stages pick for this policy from its unguided val runs
    (None: none qualifies)."""
    from colson import experiments
    from colson.grid import GridError

    spec = experiments.load_experiment(Path(__file__).resolve().parents[1] / "experiments" / "guidance.yaml")
    sweep, select = spec.stages[0], spec.stages[1]
    sweep.spec = {**sweep.spec, "methods": [{"method": "candidate", "policy": policy}], "episodes": val_episodes,
                  "workers": workers}
    try:
        (*_, chosen) = experiments.run_experiment(experiments.Experiment([sweep, select]), out / "layout", local=True)
    except GridError as exc:
        print(f"  no layout: {exc}")
        return None
    width = chosen.chosen["chosen"]["corridor_width"]
    offset = round(width / 2 - SimParams.robot_radius - chosen.chosen["chosen"]["corridor_clearance"], 3)
    shipped = (SimParams.corridor_width, SimParams.corridor_offset)
    return {} if (width, offset) == shipped else {"corridor_width": width, "corridor_offset": offset}


def one_seed(policy: str, out: Path, val_episodes: int, workers: int, layout: dict[str, float],
             companion_samples: int = 1) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    tag = f"-w{layout['corridor_width']:g}-o{layout['corridor_offset']:g}" if layout else ""

    def evaluate(split: str, scen: str, w: float) -> dict:
        samples = companion_samples if scen == "companion" and w else 1
        name = f"{split}-{scen}{tag if scen == 'corridor' else ''}-{w:g}{f'-x{samples}' if samples > 1 else ''}.json"
        return run(policy, scen, w, split, val_episodes if split == "val" else 500, workers, out / name, layout,
                   samples)

    def val(scen: str, w: float) -> dict:
        return evaluate("val", scen, w)

    def test(scen: str, w: float) -> dict:
        return evaluate("test", scen, w)

    walls = {w: val("corridor", w) for w in WALL_WEIGHTS}
    companions = {w: val("companion", w) for w in COMPANION_WEIGHTS}
    for w in COMPANION_HEAVIER:  # carry on while the heaviest weight still keeps success
        if companions[max(companions)]["success_rate"] < MIN_COMPANION_SUCCESS:
            break
        companions[w] = val("companion", w)
    # A choice at the grid's light edge is no choice: go lighter while the lightest positive weight is chosen, or
    # while no weight qualifies at all (every companion weight below 92% success).
    for sweep, lighter, choose, scen in ((walls, WALL_LIGHTER, choose_wall, "corridor"),
                                         (companions, COMPANION_LIGHTER, choose_companion, "companion")):
        for w in lighter:
            if choose(sweep) not in (None, min(v for v in sweep if v > 0)):
                break
            sweep[w] = val(scen, w)
    for w, r in sorted(walls.items()):
        print(f"  val wall:{w:g} success {r['success_rate']:.3f} Col-P {r['human_collision_rate']:.3f} "
              f"Col-W {r['wall_collision_rate']:.3f}")
    for w, r in sorted(companions.items()):
        print(f"  val companion:{w:g} success {r['success_rate']:.3f} FD {r['frechet_distance']:.3f} m")
    wall_w, comp_w = choose_wall(walls), choose_companion(companions)
    rows = {"policy": policy, "layout": layout, "wall_weight": wall_w, "companion_weight": comp_w,
            "corridor_off": test("corridor", 0), "corridor_on": test("corridor", wall_w),
            "companion_off": test("companion", 0)}
    rows["companion_on"] = test("companion", comp_w) if comp_w is not None else None
    return rows


def summary_row(rows: dict) -> dict[str, float]:
    off, on, c_off, c_on = (rows[k] for k in ("corridor_off", "corridor_on", "companion_off", "companion_on"))
    out = {"III off success": off["success_rate"], "III off Col-W": off["wall_collision_rate"],
           "III on success": on["success_rate"], "III on Col-P": on["human_collision_rate"],
           "III on Col-W": on["wall_collision_rate"], "IV off success": c_off["success_rate"],
           "IV off FD": c_off["frechet_distance"]}
    if c_on is not None:
        out |= {"IV on success": c_on["success_rate"], "IV on FD": c_on["frechet_distance"],
                "IV FD cut": 1.0 - c_on["frechet_distance"] / c_off["frechet_distance"]}
    return out


def misses(s: dict[str, float]) -> list[str]:
    """The targets a row misses: the paper's Tables III and IV, with the unguided hallway's challenge."""
    checks = {"III off success <= 10%": s["III off success"] <= 0.10,
              "III off Col-W >= 80%": s["III off Col-W"] >= 0.80,
              "III on success >= 97.2%": s["III on success"] >= 0.972,
              "III on Col-W <= 0.5%": s["III on Col-W"] <= 0.005,
              "IV off success >= 96.4%": s["IV off success"] >= 0.964,
              "IV on success >= 92%": s.get("IV on success", 0.0) >= 0.92,
              "IV FD cut >= 40%": s.get("IV FD cut", 0.0) >= 0.40}
    return [k for k, ok in checks.items() if not ok]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("policies", nargs="+", help="checkpoints (or shipped policy names), one per training seed")
    ap.add_argument("--out", type=Path, default=Path("runs/guidance-seeds"))
    ap.add_argument("--val-episodes", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--companion-samples", type=int, default=1,
                    help="guided chains per robot in the companion rows (the cheapest executed)")
    ap.add_argument("--own-layout", action="store_true",
                    help="each policy in the hallway experiments/guidance.yaml picks for it, not the shipped one")
    args = ap.parse_args()
    table = []
    for policy in args.policies:
        seed = api.make_policy(policy).policy.config.seed
        print(f"seed {seed}: {policy}", flush=True)
        out = args.out / f"seed{seed}"
        layout = {}
        if args.own_layout:
            layout = own_layout(policy, out, args.val_episodes, args.workers)
            print(f"  layout: {layout}", flush=True)
            if layout is None:
                continue
        rows = one_seed(policy, out, args.val_episodes, args.workers, layout, args.companion_samples)
        s = summary_row(rows)
        table.append((seed, rows["wall_weight"], rows["companion_weight"], s))
        print(f"  weights wall:{rows['wall_weight']:g} companion:{rows['companion_weight']}; misses: "
              f"{', '.join(misses(s)) or 'none'}", flush=True)
    if not table:
        print("no policy has a hallway that meets the layout rule")
        return
    cols = list(table[0][3])
    print("\n| seed | wall | companion | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 3) + "|")
    for seed, ww, cw, s in table:
        print(f"| {seed} | {ww:g} | {cw} | " + " | ".join(_fmt(c, s.get(c)) for c in cols) + " |")
    for name, fn in (("mean", np.mean), ("std", lambda v: np.std(v, ddof=1) if len(v) > 1 else 0.0)):
        vals = [fn([s[c] for *_, s in table if c in s]) for c in cols]
        print(f"| {name} | | | " + " | ".join(_fmt(c, v) for c, v in zip(cols, vals)) + " |")


def _fmt(col: str, v) -> str:
    if v is None:
        return "-"
    return f"{v:.3f} m" if col.endswith("FD") else f"{100 * v:.1f}%"


if __name__ == "__main__":
    main()

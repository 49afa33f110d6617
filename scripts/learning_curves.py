"""How did runs' val success, training outcomes and critics' mean Q move over training, side by side?

Reads each RUN folder's val.csv (val success) and progress.csv (training success and timeout rates over the last
episodes, and q1, the first critic's mean Q on the minibatches) and draws them against training episodes, one
line per run, in one figure; prints the same as a table at every validation.

    python scripts/learning_curves.py RUN [RUN ...] --out curves.png [--labels A B ...]
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path


def _read(path: Path) -> dict[str, list[float]]:
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    keys = rows[0] if rows else {}
    return {k: [float(r[k]) if r[k] not in ("", "nan") else float("nan") for r in rows] for k in keys}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders (progress.csv and val.csv)")
    ap.add_argument("--out", type=Path, required=True, help="figure (.png, .svg or .pdf)")
    ap.add_argument("--labels", nargs="*", default=None, help="one per run (default: the folder names)")
    args = ap.parse_args()
    labels = args.labels or [r.name for r in args.runs]
    if len(labels) != len(args.runs):
        ap.error(f"--labels: {len(args.runs)} runs need {len(args.runs)} labels; got {len(labels)}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13.5, 3.8))
    for k, (run, label) in enumerate(zip(args.runs, labels)):
        val, prog = _read(run / "val.csv"), _read(run / "progress.csv")
        colour = f"C{k % 10}"
        axes[0].plot(val["episodes"], [100 * v for v in val["val_success"]], "o-", color=colour, label=label)
        axes[1].plot(prog["episodes"], [100 * v for v in prog["success_rate"]], color=colour, label=f"{label} success")
        axes[1].plot(prog["episodes"], [100 * v for v in prog["timeout_rate"]], ":", color=colour,
                     label=f"{label} timeouts")
        axes[2].plot(prog["episodes"], prog["q1"], color=colour, label=label)
        print(f"{label} ({run}):")
        for e, s, t in zip(val["episodes"], val["val_success"], val["val_timeout"]):
            near = min(range(len(prog["episodes"])), key=lambda i: abs(prog["episodes"][i] - e))
            print(f"  episode {e:6.0f}  val success {100 * s:5.1f} %  val timeouts {100 * t:5.1f} %  "
                  f"training success {100 * prog['success_rate'][near]:5.1f} %  mean Q {prog['q1'][near]:.3f}")
    for ax, title in zip(axes, ("val success [%]", "training success / timeouts [%]", "critic mean Q")):
        ax.set_xlabel("training episodes")
        ax.set_title(title, fontsize="medium")
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-2, 102)
    axes[1].set_ylim(-2, 102)
    axes[0].legend(frameon=False, fontsize="small")
    axes[1].legend(frameon=False, fontsize="x-small", ncol=2)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

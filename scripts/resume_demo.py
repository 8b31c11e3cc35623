"""A killed-and-resumed run next to an uninterrupted one: the curves join without a gap or a duplicate.

    python scripts/resume_demo.py                             # outputs/scripts/resume.png
    python scripts/resume_demo.py --out docs/img/resume.png   # refresh the README's figure

Runs the same small training twice (``debug=tiny`` sizes, 1200 env steps): once straight through, once stopped
with SIGTERM after its first checkpoint and resumed with ``hydra.run.dir=<dir>`` alone. Plots both runs'
``train.csv`` model loss against env steps, marks where the second was stopped, and prints the step counts.
"""
from __future__ import annotations

import argparse
import csv
import pathlib
import signal
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
ARGS = ["debug=tiny", "total_steps=1200", "checkpoint.every=120", "eval.every=400", "progress=false"]


def _train(run_dir, *extra):
    return [sys.executable, "-m", "training.train", f"hydra.run.dir={run_dir}", *extra]


def _rows(path):
    with open(path) as f:
        return [{k: float(v) for k, v in r.items() if v} for r in csv.DictReader(f)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "outputs" / "scripts" / "resume.png"),
                    help="the figure (docs/img/resume.png: the README's; default: under outputs/, so a clone "
                         "stays clean)")
    ap.add_argument("--stop-after", type=float, default=1.0, help="seconds after the first checkpoint")
    args = ap.parse_args()
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="resume_demo_"))
    straight, cut = tmp / "straight", tmp / "cut"
    subprocess.run(_train(straight, *ARGS), cwd=ROOT, check=True, capture_output=True)
    proc = subprocess.Popen(_train(cut, *ARGS), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    while not (cut / "checkpoint.pt").exists() and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(args.stop_after)
    proc.send_signal(signal.SIGTERM)
    err = proc.communicate()[1].strip().splitlines()[-1]
    stopped_at = max(int(r["step"]) for r in _rows(cut / "train.csv"))
    subprocess.run(_train(cut, "progress=false"), cwd=ROOT, check=True, capture_output=True)
    a, b = _rows(straight / "train.csv"), _rows(cut / "train.csv")
    steps_b = [int(r["step"]) for r in b]
    print(f"stopped: {err}")
    print(f"rows: straight {len(a)}, killed+resumed {len(b)}; duplicate steps {len(steps_b) - len(set(steps_b))}; "
          f"same steps as the straight run: {steps_b == [int(r['step']) for r in a]}; "
          f"same losses: {[r['loss_model'] for r in a] == [r['loss_model'] for r in b]}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot([r["step"] for r in a], [r["loss_model"] for r in a], lw=3, alpha=0.35, label="uninterrupted")
    before = [r for r in b if r["step"] <= stopped_at]
    after = [r for r in b if r["step"] > stopped_at]
    ax.plot([r["step"] for r in before], [r["loss_model"] for r in before], "o-", ms=3, lw=1,
            label="stopped by SIGTERM")
    ax.plot([r["step"] for r in after], [r["loss_model"] for r in after], "s-", ms=3, lw=1,
            label="resumed (hydra.run.dir=<dir>)")
    ax.axvline(stopped_at, color="k", ls=":", lw=1)
    ax.set_xlabel("env steps")
    ax.set_ylabel("model loss (train.csv)")
    ax.set_title("a killed-and-resumed run joins the uninterrupted one", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    pathlib.Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

"""The Python environment's two benchmark rows (docs/measurements.md, "The Python environment").

    python python/benchmarks/timing.py realtime   # q_learning.py over a virtual-brick pty
    python python/benchmarks/timing.py overhead   # env.step() steps/s vs `--speed max`

``realtime`` serves ``nxt-learn virtual-brick --pty --latency bluetooth``, runs the Q-learning
example on it for 200 steps of real time and reads the periods the run loop recorded in the
run's steps.csv: p99 |period - 250 ms|, the longest period, overruns, the sense-to-act gap.

``overhead`` times N steps of ``env.step()`` on the sim (virtual time; a fixed cycle of
actions, so the agent costs nothing) against ``nxt-learn learn --speed max`` for as many steps,
both recording their run directory the same way.

The nxt-learn binary is $NXT_LEARN_BIN, else target/release/nxt-learn, else on PATH.
"""

import argparse
import csv
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

import nxt_learn

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parents[1]
sys.path.insert(0, str(HERE.parent / "examples"))


def binary():
    for c in (
        os.environ.get("NXT_LEARN_BIN"),
        str(REPO / "target" / "release" / "nxt-learn"),
        shutil.which("nxt-learn"),
    ):
        if c and os.access(c, os.X_OK):
            return c
    sys.exit("no nxt-learn binary: cargo build --release, or set NXT_LEARN_BIN")


def percentile(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q / 100 * (len(xs) - 1))))]


def realtime(args):
    import q_learning

    brick = subprocess.Popen(
        [binary(), "virtual-brick", "--pty", "--latency", args.latency],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        pty = brick.stdout.readline().strip()
        with tempfile.TemporaryDirectory() as tmp:
            run_dir = os.path.join(tmp, "run")
            if args.cli:
                # The same run from the CLI, its own agent choosing: the loop's own figure.
                cmd = [binary(), "learn", "--port", f"bt:{pty}", "--steps", str(args.steps),
                       "--seed", str(args.seed), "--no-keys", "--quiet", "--run-dir", run_dir]
                if args.pipeline:
                    cmd += ["--pipeline", args.pipeline]
                subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            else:
                q_learning.learn(
                    args.seed, port=f"bt:{pty}", steps=args.steps, run_dir=run_dir,
                    pipeline=args.pipeline,
                )
            with open(os.path.join(run_dir, "summary.json")) as f:
                overruns = json.load(f)["timing"]["overruns"]
            with open(os.path.join(run_dir, "steps.csv")) as f:
                rows = list(csv.DictReader(f))
            with open(os.path.join(run_dir, "trace.jsonl")) as f:
                plan = next((l for l in f if '"plan"' in l), "").strip()
    finally:
        brick.kill()
        brick.wait()
    # The first step's period runs from the set-up's end, not from a boundary.
    periods = [float(r["period_ms"]) for r in rows[1:]]
    gaps = [float(r["gap_ms"]) for r in rows if r["gap_ms"]]
    dev = [abs(p - 250.0) for p in periods]
    who = "the CLI" if args.cli else "q_learning.py"
    print(f"{who} over virtual-brick --pty --latency {args.latency}; {plan}")
    print(
        "| steps | p99 \\|period − 250\\| ms | max period ms | overruns | gap p50 ms | gap p99 ms |\n"
        "|---|---|---|---|---|---|\n"
        f"| {len(rows)} | {percentile(dev, 99):.2f} | {max(periods):.2f} | {overruns} "
        f"| {percentile(gaps, 50):.0f} | {percentile(gaps, 99):.0f} |"
    )


def overhead(args):
    with tempfile.TemporaryDirectory() as tmp:
        env = nxt_learn.NxtEnv(steps=args.steps, run_dir=os.path.join(tmp, "py"))
        env.reset(seed=1)
        t0 = time.perf_counter()
        for i in range(args.steps):
            env.step(i % 4)
        py = time.perf_counter() - t0
        env.close()
        t0 = time.perf_counter()
        subprocess.run(
            [binary(), "learn", "--speed", "max", "--steps", str(args.steps), "--seed", "1",
             "--no-keys", "--quiet", "--run-dir", os.path.join(tmp, "cli")],
            check=True, stdout=subprocess.DEVNULL,
        )
        cli = time.perf_counter() - t0
    print(
        "| steps | env.step() steps/s | `--speed max` steps/s | ratio |\n"
        "|---|---|---|---|\n"
        f"| {args.steps} | {args.steps / py:.0f} | {args.steps / cli:.0f} | {cli / py:.2f} |"
    )


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="what", required=True)
    r = sub.add_parser("realtime")
    r.add_argument("--steps", type=int, default=200)
    r.add_argument("--seed", type=int, default=1)
    r.add_argument("--latency", default="bluetooth")
    r.add_argument("--pipeline", default=None, help="auto (default), on or off")
    r.add_argument("--cli", action="store_true", help="run the CLI instead, for comparison")
    o = sub.add_parser("overhead")
    o.add_argument("--steps", type=int, default=20000)
    args = p.parse_args()
    {"realtime": realtime, "overhead": overhead}[args.what](args)


if __name__ == "__main__":
    main()

"""Tabular Q-learning on nxt-learn's wander-1 with the thesis's parameters (Table 3.4).

    python python/examples/q_learning.py                 # seed 1 on the virtual brick
    python python/examples/q_learning.py --seeds 1-10    # one run per seed, and a tally
    python python/examples/q_learning.py --port bt:/dev/pts/3 --steps 200

Each run learns for --steps steps of 250 ms (virtual time on the sim) and checks its
greedy policy against the thesis's Table 3.3; every run writes a run directory under runs/
(`nxt-learn report DIR` plots it).
"""

import argparse

import numpy as np

import nxt_learn

ALPHA, GAMMA, EPSILON = 0.02, 0.9, 0.3  # thesis Table 3.4


def learn(seed, **env_args):
    env = nxt_learn.NxtEnv(task="wander1", **env_args)
    rng = np.random.default_rng(seed)
    q = np.zeros((env.observation_space.n, env.action_space.n))
    s, _ = env.reset(seed=seed)
    truncated = False
    while not truncated:
        if rng.random() < EPSILON:
            a = int(rng.integers(env.action_space.n))
        else:  # greedy, ties broken at random
            a = int(rng.choice(np.flatnonzero(q[s] == q[s].max())))
        s2, r, _, truncated, info = env.step(a)
        q[s, a] += ALPHA * (r + GAMMA * q[s2].max() - q[s, a])
        s = s2
    env.close()
    policy = [int(a) for a in q.argmax(axis=1)]
    return policy, nxt_learn.is_optimal("wander1", policy), env.current_run_dir


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="1", help="a seed, or a range such as 1-10")
    p.add_argument("--port", default="sim")
    p.add_argument("--link-model", default=None)
    p.add_argument("--steps", type=int, default=2000)
    args = p.parse_args()
    lo, _, hi = args.seeds.partition("-")
    seeds = range(int(lo), int(hi or lo) + 1)
    learned = 0
    for seed in seeds:
        policy, ok, run_dir = learn(
            seed, port=args.port, steps=args.steps, link_model=args.link_model
        )
        learned += bool(ok)
        thesis = " ".join(str(a + 1) for a in policy)  # 1-based, as the thesis prints it
        print(f"seed {seed}: policy {thesis} {'= Table 3.3' if ok else 'not Table 3.3'} ({run_dir})")
    print(f"learned Table 3.3 on {learned} of {len(seeds)} seeds")


if __name__ == "__main__":
    main()

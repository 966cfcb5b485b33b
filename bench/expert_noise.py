"""Expert success under DART-style action noise (the executed arm action is the expert's plus
N(0, noise) per axis; the expert corrects in closed loop), one env per robot, seeds 10000..

    python bench/expert_noise.py [--task PushCube] [--noise 0.005] [-n 30] [--level L3]
"""
import argparse
import time

from s2r.envs import make_env
from s2r.envs.experts import make_expert
from s2r.robots import ROBOTS
from s2r.trainers.demos import play_episode

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="PushCube")
    ap.add_argument("--robots", nargs="*", default=None)
    ap.add_argument("--noise", type=float, default=0.005)
    ap.add_argument("-n", type=int, default=30)
    ap.add_argument("--level", default="L3")
    a = ap.parse_args()
    t = time.time()
    print(f"| robot | {a.task} {a.level} noise {a.noise} | mean length |\n|---|---|---|")
    for robot in a.robots or ROBOTS.names():
        env = make_env(a.task, robot, "front", a.level, obs_mode="state_dict")
        expert = make_expert(a.task, robot)
        runs = [play_episode(env, expert, s, noise=a.noise)[1] for s in range(10_000, 10_000 + a.n)]
        env.close()
        ok = sum(r["success"] for r in runs)
        print(f"| {robot} | {ok}/{a.n} | {sum(r['length'] for r in runs) / a.n:.1f} |", flush=True)
    print(f"\nseeds 10000..{10_000 + a.n - 1}, wall {time.time() - t:.0f} s")

"""``s2r sysid``'s fit time and accuracy against log length, on known-answer logs of s2r's own
simulated arms (``domain_rand.sysid.record_known_log``: commands at 10 Hz, states at 100 Hz,
position noise). Prints one markdown row per (robot, seconds, seed): the recovered latency (s),
stiffness and damping scales against the truth, RMS tracking error before/after and the fit time.

    python bench/sysid.py --robots piper --seconds 8 12 --seeds 1 2
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np


def main() -> None:
    from s2r.domain_rand import sysid

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", nargs="+", default=["piper"])
    ap.add_argument("--seconds", nargs="+", type=float, default=[8.0, 12.0, 24.0])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1])
    ap.add_argument("--latency-steps", type=int, default=2)
    ap.add_argument("--stiffness", type=float, default=0.7)
    ap.add_argument("--damping", type=float, default=1.3)
    ap.add_argument("--noise", type=float, default=0.001)
    ap.add_argument("--bootstrap", type=int, default=3)
    a = ap.parse_args()
    truth = sysid.Truth(a.latency_steps, a.stiffness, a.damping, a.noise)
    print(f"truth: latency {truth.latency_steps} steps ({truth.latency_steps * 0.05:.2f} s), stiffness "
          f"x{truth.stiffness_scale}, damping x{truth.damping_scale}, noise {truth.noise}\n")
    print("| robot | log s | seed | latency s (arm median) | stiffness x | damping x | d/k vs truth | "
          "stiffness fitting as well (truth in?) | RMS before mrad | RMS after mrad | fit s | replays |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for robot in a.robots:
            rep = sysid.Replayer(robot)  # one simulator per robot, as a user's repeated fits would
            try:
                for seconds in a.seconds:
                    for seed in a.seeds:
                        log = sysid.record_known_log(Path(tmp) / f"{robot}-{seconds}-{seed}.mcap", robot, truth,
                                                     seconds=seconds, seed=seed)
                        res, _, _ = sysid.identify([log], robot, bootstrap=a.bootstrap, max_latency_s=0.3,
                                                   rep=rep)
                        arm = res.arm_mask()
                        ks, kd = float(np.median(res.stiffness_scale[arm])), float(np.median(res.damping_scale[arm]))
                        ratio = (kd / ks) / (truth.damping_scale / truth.stiffness_scale)
                        k_lo = ks * float(np.median(res.level_low[arm]))
                        k_hi = ks * float(np.median(res.level_high[arm]))
                        inside = "yes" if k_lo <= truth.stiffness_scale <= k_hi else "no"
                        print(f"| {robot} | {seconds:g} | {seed} | {np.median(res.latency_s[arm]):.3f} | "
                              f"{ks:.3f} ± {np.median(res.stiffness_scale_std[arm]):.3f} | "
                              f"{kd:.3f} ± {np.median(res.damping_scale_std[arm]):.3f} | {ratio:.3f} | "
                              f"{k_lo:.2f}-{k_hi:.2f} ({inside}) | "
                              f"{1e3 * np.mean(res.rms_before[arm]):.1f} | {1e3 * np.mean(res.rms_after[arm]):.2f} | "
                              f"{res.fit_seconds:.1f} | {res.rollouts} |", flush=True)
            finally:
                rep.close()


if __name__ == "__main__":
    main()

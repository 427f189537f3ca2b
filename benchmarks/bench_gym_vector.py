"""Gymnasium vector throughput: the native ``UAVPursuitVectorEnv`` against Gymnasium's
``SyncVectorEnv`` of the single-UAV env, same id, same run.

    python benchmarks/bench_gym_vector.py [--repeats 5] [--num-envs 1024] [--out results/bench_gym_vector.json]

Both are ``uav_pursuit/UAVTrack-v0`` (one UAV, worst-case evader) built with
``gym.make_vec``: ``vectorization_mode="vector_entry_point"`` (one batched core) and
``"sync"`` (one ``UAVTrackEnv`` per sub-env, both in SAME_STEP autoreset mode). The loop
steps pre-sampled actions and lets the vector env auto-reset, as a training loop does.
Throughput is sub-env steps/s, the median of ``--repeats`` interleaved timed repeats after a
warm-up; the ratio is taken within the run. numba's thread count set to 1 for the run keeps
both on one core.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402

import uav_pursuit_env  # noqa: E402, F401  (registers the ids)
from benchmarks.common import machine, one_numba_thread, write_result  # noqa: E402

ENV_ID = "uav_pursuit/UAVTrack-v0"


def step_rate(envs, steps: int) -> float:
    envs.reset(seed=0)
    acts = np.random.default_rng(0).uniform(-1, 1, (16, envs.num_envs, 2)).astype(np.float32)
    t0 = time.perf_counter()
    for k in range(steps):
        envs.step(acts[k % 16])
    return steps * envs.num_envs / (time.perf_counter() - t0)


@one_numba_thread
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--num-envs", type=int, default=1024)
    ap.add_argument("--native-steps", type=int, default=250, help="vector steps per repeat (> one episode)")
    ap.add_argument("--sync-steps", type=int, default=250)
    ap.add_argument("--out", type=Path, default=Path("results/bench_gym_vector.json"))
    args = ap.parse_args(argv)

    native = gym.make_vec(ENV_ID, num_envs=args.num_envs, vectorization_mode="vector_entry_point")
    same_step = {"autoreset_mode": AutoresetMode.SAME_STEP}
    sync = gym.make_vec(ENV_ID, num_envs=args.num_envs, vectorization_mode="sync", vector_kwargs=same_step)
    step_rate(native, 20)  # warm-up
    step_rate(sync, 5)
    nat, syn = [], []
    for _ in range(args.repeats):
        nat.append(step_rate(native, args.native_steps))
        syn.append(step_rate(sync, args.sync_steps))
    med = statistics.median
    result = {
        "native_sub_env_steps_per_s": med(nat),
        "sync_vector_env_sub_env_steps_per_s": med(syn),
        "ratio_native_vs_sync": med(nat) / med(syn),
        "num_envs": args.num_envs,
        "env_id": ENV_ID,
        "repeats": args.repeats,
        "raw": {"native": nat, "sync": syn},
        "gymnasium": gym.__version__,
        "machine": machine(),
    }
    print(f"{ENV_ID}, {args.num_envs} sub-envs{'':14s} {'median':>14s}")
    print(f"{'UAVPursuitVectorEnv (vector_entry_point)':52s} {med(nat):>11,.0f} steps/s")
    print(f"{'SyncVectorEnv of UAVTrackEnv (sync)':52s} {med(syn):>11,.0f} steps/s")
    print(f"ratio native / sync: {result['ratio_native_vs_sync']:.0f}x")
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The project's benchmarks, as an installed package: each ``bench_<name>`` module has a
``main(argv, prog)`` that ``uav-pursuit bench <name> [ARGS]`` calls in-process, and each
still runs as a script from a checkout (``python benchmarks/bench_env.py``) or as a module
(``python -m benchmarks.bench_env``).

* :mod:`benchmarks.bench_env`: env throughput against mpe2's ``simple_tag``;
* :mod:`benchmarks.bench_baseline`: the tracker's decisions per second and optimality gaps;
* :mod:`benchmarks.bench_train`: PPO throughput, native VecEnv against SuperSuit.
"""

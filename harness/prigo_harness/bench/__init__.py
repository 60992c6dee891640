"""Benchmarks of the harness (``python -m prigo_harness bench-<name>``): the core, the
models and kernels, the runner and its workers, scale-out, stepping, the envs, rendering,
served and native LeRobot policies, training. Each measures its rows side by side in one
run and writes its report under ``results/bench/``."""

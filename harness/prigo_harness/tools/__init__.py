"""Commands that measure the harness itself (``python -m prigo_harness <command>``):
benchmarks of the core, the models, the runner, scale-out, stepping and envs; the
native-vs-robosuite stepping verification; the experts' report."""

"""Suite kinds that bring their own simulator. ``metaworld/``: Meta-World's MT10 / MT50 as
a suite kind (its env, task variations, scripted expert, oracle and demo recorder). The
LIBERO-style suites and the chains share the robosuite scene of ``envs/``; what every
kind is, is :mod:`prigo_harness.suite_kinds`'s."""

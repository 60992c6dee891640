"""Suite kinds, one subpackage each: ``libero/`` (the LIBERO-style suites' demo recorder;
their env, scene, experts and oracle are the robosuite machinery of ``envs/``, shared
with the chains), ``chains/`` (the chain env and its subtask demos) and ``metaworld/``
(Meta-World's MT10 / MT50 with their own simulator: env, task variations, scripted
expert, oracle and demo recorder). What every kind is, is :mod:`prigo_harness.suite_kinds`'s."""

"""The LIBERO-style suites as a suite kind: demos.py (their demo recorder). Their env
(:class:`prigo_harness.envs.gym_env.SuiteEnv`), scene, experts and oracle are the
robosuite machinery of ``envs/`` and ``policies/oracle.py``, which the chains build on
too; :mod:`prigo_harness.suite_kinds` names them all."""

"""The CALVIN-like chains as a suite kind: env.py (the chain env on the robosuite scene of
``envs/``: five subtasks in a row, scored by how many it completes, and the chain file
``suites/chains.json``), demos.py (chains cut into subtask demos). Entry points:
:mod:`prigo_harness.suite_kinds`."""

"""prigo-harness: PriGo primitive guidance for sampling-based robot policies.

Submodules: :mod:`prigo_harness.method` (the paper's method from the Rust core: labels, soft
classification, guidance, samplers), :mod:`prigo_harness.errors`,
:mod:`prigo_harness.envs` (robosuite suites; imports robosuite). Importing the package
itself loads nothing heavy.
"""

__version__ = "0.1.0"

"""Meta-World (MT10, MT50) as a suite kind: env.py (Meta-World's own envs and success signal
behind the harness's Gymnasium interface), tasks.py (the suite files and the benchmark's
stored task variations), expert.py (its scripted policies), oracle.py (the oracle target
from them), demos.py (demos recorded from them). Entry points: :mod:`prigo_harness.suite_kinds`."""

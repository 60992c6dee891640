"""Reports and checks that are not the benchmark itself (``python -m prigo_harness
<command>``): the experts' report, Meta-World's experts and tables, pair divergence, the
native-vs-robosuite stepping verification, the vision row's report."""

"""The benchmark run: the typed config (:mod:`.config`), its episodes (:mod:`.episodes`),
the worker that runs one (:mod:`.worker`), where they run (:mod:`.executors`), the run
folder (:mod:`.records`), its tables, plots and nightly trends (:mod:`.tables`,
:mod:`.plots`, :mod:`.trend`), and ``python -m prigo_harness run`` (:mod:`.runner`)."""

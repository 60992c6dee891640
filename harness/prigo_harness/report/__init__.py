"""What a person looks at after a run: paired rollout videos and the run's HTML report.

- :mod:`.frames`: an offscreen camera on an episode env's own simulator (read only);
- :mod:`.pair_video`: two arms' frames side by side with their primitive strips, as MP4;
- :mod:`.replay`: re-runs recorded episodes from their keys with the camera on, checks
  that they reproduce their records, and renders the pairs (``run --video N``,
  ``python -m prigo_harness replay``);
- :mod:`.paired`: per cell, which pairs guidance won, lost or tied;
- :mod:`.html` and :mod:`.markdown`: ``report/index.html`` of a run folder and
  ``index.html`` of the nightly trend folder (``python -m prigo_harness report``).

Videos are made by *replaying* episodes after the run, not by rendering inside it: the
run path (workers, executors, records) is exactly the one without ``--video``, and a
replay whose record differs from the recorded one is reported, so a video never shows
an episode other than the one in the tables without saying so.
"""

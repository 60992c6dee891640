"""Guidance calibration (``python -m prigo_harness calibrate``): settings chosen per policy
on the calibration init states (50-59), written as the guidance profile every run reads,
and its report."""

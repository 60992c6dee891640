"""Policies and primitive predictors behind one interface: the protocols a user's policy
implements (:mod:`.protocols`), the shipped candle networks (:mod:`.checkpoints`,
:mod:`.native`, their observation vector :mod:`.obs`) and the Gymnasium wrapper that
samples and guides their chunks (:mod:`.wrapper`); LeRobot DiffusionPolicy checkpoints
run natively (:mod:`.lerobot_native`) and the policies a run names by an address
(:mod:`.external`)."""

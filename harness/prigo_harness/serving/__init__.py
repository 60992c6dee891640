"""Policies served from their own process and environment (openpi / LeRobot async style):
the wire format (:mod:`.protocol`), the observation features a served policy sees
(:mod:`.observation`), the server (:mod:`.server`; ``python -m prigo_harness serve``,
:mod:`.serve`), the harness's client (:class:`~.client.RemotePolicy`), the LeRobot
DiffusionPolicy adapter (:mod:`.lerobot_policy`), LeRobot datasets from the suites' demos
(``export-lerobot``: :mod:`.export` in the harness, :mod:`.lerobot_dataset` in the policy
environment) and a plain-torch example policy (:mod:`.torch_example`). Nothing here
imports a simulator, torch or lerobot at import time: the server runs in the policy
environment (``.venv-policy``: torch and LeRobot, no robosuite)."""

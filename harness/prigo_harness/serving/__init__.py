"""Policies served from their own process and environment (openpi / LeRobot async style):
the wire format (:mod:`.protocol`), the observation features a served policy sees
(:mod:`.observation`), the server (:mod:`.server`, ``python -m prigo_harness serve``),
the harness's client (:mod:`.client`, :class:`~.client.RemotePolicy`), the LeRobot
adapters (:mod:`.lerobot_policy`, :mod:`.lerobot_dataset`) and a plain-torch example
(:mod:`.torch_example`). Nothing here imports a simulator: the server runs in a policy
environment (``.venv-policy``) that has torch and LeRobot but no robosuite."""

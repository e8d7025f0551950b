"""Tooling on the orchestration side: `marl-uav scenario` (what a scenario looks like) and
`marl-uav bench` (throughput of the envs, the simulator and the trainer)."""

"""The logit table: the numpy contract between the split CNN and the simulator.

`table` (the `LogitTable` file format and its checks), `synthetic` (a synthetic table for tests)
and `resolve` (a scenario's `data.table` setting to a validated table). numpy only: the sim and
the envs stand on this package, never on `marl_uav.inference`, which trains the CNN (torch) and
builds tables from it.
"""

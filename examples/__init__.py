"""Recipes: each MARL library a user might bring, on the view of the env it consumes best.

Each module has `main(steps, seed)` (what the tests call at tiny budgets, see
tests/test_ecosystem.py) and runs as a script, from the repo root
(`python -m examples.sb3_ppo_parallel --steps 20000`) or from any directory
(`python path/to/examples/sb3_ppo_parallel.py --steps 20000`). `--steps` is the budget in
agent-steps in every recipe (`examples._cli`). docs/ecosystem.md has the consumer table
(`examples/consumer_table.py` measures it).
"""

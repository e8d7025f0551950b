"""Recipes: each MARL library a user might bring, on the view of the env it consumes best.

Each module has `main(steps, seed)` (what the tests call at tiny budgets, see
tests/test_ecosystem.py) and runs as a script: `python -m examples.sb3_ppo_parallel --steps 20000`.
docs/ecosystem.md has the consumer table.
"""

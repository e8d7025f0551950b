# The structured_planned recipe (configs/train/structured_planned.yaml) trained on the accuracy it
# is scored on (ours; docs/results/reward_alignment.md): `reward.inference: expected_errors` charges
# each answer 1 − P(it is right | the sample's local entropy), fitted on the DRL-train split, in
# place of the paper's cross-entropy, which on the shipped tables ranks the smaller ratios first.
# expected_errors was chosen on the validation split over the cross-entropy and over `errors`
# (the 0/1 loss): with this recipe on the trade-off scenario at K = 4 and 6, and with the
# structured recipe's observation (no outlook, no mask) and the planned flight on the paper's
# scenario at K = 4. With it, exploring over 0.7 of the episodes (over structured_planned's 0.5)
# was chosen on validation at trade-off K = 6: 82.26 ± 0.03 % against 82.11 ± 0.28 %, where one
# seed's planner had kept the duty path. The results file has the commands.
# On the paper's scenario it is run with the actor step's row budget (`--set train.actor_gd_rows=768`)
# and, where U >= 8, `--set train.router_update=gating`: one setting for K = 2 ... 64, chosen on
# validation, that meets issue 21's cost bars (`marl-uav bench --section train_ours`).
scenario:
  observation:
    extra_features: true
    outlook: true
    outlook_of: plan
  reward:
    inference: expected_errors
train:
  team:
    heading: planned
  nets:
    critic_arch: factorised
    actor_arch: equivariant
    expert_mask: outlook
  plan:
    plan_grid: 5
    plan_explore: 0.7
    plan_eval_episodes: 300

# The main job (`marl-uav run`): HDRL-MoE on the paper's default scenario (§V-A: K = 4, U = 2,
# d_max = 0.8 km), trained with Table II's hyper-parameters, compared with FT and GI, the
# heuristic baselines and the bounds on 200 fixed test episodes. Values only: every field is
# documented on its dataclass (marl_uav/config.py, marl_uav/hdrl/config.py,
# marl_uav/evaluation/config.py). Shrink a run with --set train.loop.episodes=50.
scenario:
  seed: 3               # GD placement with the paper's feasibility regime (docs/choices.md)
  data:
    table: shipped        # the packaged Fashion-MNIST logit table (use `synthetic` for quick checks)
train:
  team:                 # the agent groups' parts (configs/train/*.yaml: the paper's other methods)
    heading: learned
    router: learned
    experts: learned
    inference_net: moe
    critics: unified
  loop:
    episodes: 5000
    seed: 0
    episodes_per_collect: 1
  optim:
    lr_actor: 0.0001
    lr_critic: 0.001
    tau_actor: 0.001
    tau_critic: 0.001
    gamma: 1.0
    batch_episodes: 64
    replay_episodes: 1000
    updates_per_episode: 1
  explore:
    tau_xi0: 0.5
    tau_omega0: 0.5
    heading_noise_var0: 0.1
    decay: 0.995
    temperature_floor: 0.05
  objective:
    constraint: fixed
eval:
  episodes: 200
  split: test
run:
  methods: [hdrl_moe, ft, gi]

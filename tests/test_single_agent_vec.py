"""The native SB3 VecEnv over the batched sim (`marl_uav.single_agent_vec_env`): SB3's VecEnv
contract (shapes, auto-reset with `terminal_observation`, `seed()`), parity with a `DummyVecEnv`
of `single_agent_env`s on the same seeds, strict actions, PPO(seed=0) reproducible, the bench."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv  # noqa: E402

import marl_uav  # noqa: E402

S = ["data.table=synthetic", "data.synthetic_samples=200"]
# unequal sizes (K ≠ U ≠ n_sync, B ≠ K) so an axis mix-up shows
SHAPES = [[*S, "gds.count=3", "offload.max_offload=2"], [*S, "gds.count=5", "offload.max_offload=2"]]
AGENTS = ["router", "experts", "uav"]


pytestmark = pytest.mark.usefixtures("one_thread")


def _steps_per_episode(venv) -> int:
    w = venv.world
    return w.num_slots if venv.agent == "uav" else int(w.schedule.is_decision_N.sum())


def _actions(space, b: int, rng: np.random.Generator) -> np.ndarray:
    if hasattr(space, "nvec"):
        return rng.integers(0, space.nvec, size=(b, len(space.nvec)))
    return rng.uniform(-1, 1, size=(b, *space.shape)).astype(np.float32)


@pytest.mark.parametrize("agent", AGENTS)
@pytest.mark.parametrize("overrides", SHAPES)
def test_sb3_vecenv_contract_shapes_and_auto_reset(agent: str, overrides: list[str]) -> None:
    b = 7
    venv = marl_uav.single_agent_vec_env(agent, overrides=overrides, num_envs=b)
    assert isinstance(venv, VecEnv) and venv.num_envs == b
    assert venv.seed(5) == [5 + i for i in range(b)]
    obs = venv.reset()
    assert obs.shape == (b, *venv.observation_space.shape) and obs.dtype == np.float32
    assert all(o in venv.observation_space for o in obs)
    assert [i["episode_seed"] for i in venv.reset_infos] == list(range(5, 5 + b))
    rng = np.random.default_rng(0)
    n = _steps_per_episode(venv)
    for t in range(2 * n):  # two episodes: one auto-reset in between, another at the end
        obs, rew, dones, infos = venv.step(_actions(venv.action_space, b, rng))
        assert obs.shape == (b, *venv.observation_space.shape) and rew.shape == (b,) and rew.dtype == np.float32
        assert dones.shape == (b,) and dones.dtype == bool and len(infos) == b
        assert np.all(np.isfinite(rew)) and all(o in venv.observation_space for o in obs)
        end = (t + 1) % n == 0
        assert bool(dones.all()) == end and bool(dones.any()) == end  # lockstep: all end together
        for i, info in enumerate(infos):
            assert ("terminal_observation" in info) == end
            if end:
                term = info["terminal_observation"]
                assert term.shape == venv.observation_space.shape and term[0] == pytest.approx(1.0)  # n/N = 1
                assert info["TimeLimit.truncated"] is False
                assert obs[i][0] < 1.0  # returned: the next episode's first observation (n/N < 1)
        if end:
            assert venv.state.slot < venv.world.num_slots  # the fresh episodes run
    # the env's attribute protocol SB3 uses
    assert venv.get_attr("render_mode") == [None] * b and venv.env_is_wrapped(object) == [False] * b
    assert venv.get_attr("agent", indices=[0, 2]) == [agent, agent]


@pytest.mark.parametrize("agent", AGENTS)
@pytest.mark.parametrize("overrides", SHAPES)
def test_each_env_is_single_agent_envs_episode_on_the_same_seed(agent: str, overrides: list[str]) -> None:
    """seed(s): env i plays single_agent_env's episode s + i and continues its seed stream through
    the auto-reset, observation for observation, reward for reward (a DummyVecEnv of them)."""
    b = 3
    native = marl_uav.single_agent_vec_env(agent, overrides=overrides, num_envs=b)
    dummy = DummyVecEnv([lambda: marl_uav.single_agent_env(agent, overrides=overrides) for _ in range(b)])
    native.seed(11)
    dummy.seed(11)
    o1, o2 = native.reset(), dummy.reset()
    np.testing.assert_array_equal(o1, o2)
    for r1, r2 in zip(native.reset_infos, dummy.reset_infos):
        assert r1["episode_seed"] == r2["episode_seed"]
        assert r1["reward_before_first_decision"] == r2["reward_before_first_decision"]
    rng = np.random.default_rng(1)
    n = _steps_per_episode(native)
    for _ in range(2 * n + 1):
        a = _actions(native.action_space, b, rng)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = native.step(a.copy()), dummy.step(a.copy())
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for x, y in zip(i1, i2):
            assert ("terminal_observation" in x) == ("terminal_observation" in y)
            if "terminal_observation" in x:
                np.testing.assert_array_equal(x["terminal_observation"], y["terminal_observation"])
    assert [e.unwrapped.ep.seed for e in dummy.envs] == native.episode_seeds  # the third episodes


def test_same_seed_same_episodes_and_ppo_seed_0_reproduces() -> None:
    from stable_baselines3 import PPO

    def episodes(seed: int) -> tuple[np.ndarray, np.ndarray]:
        venv = marl_uav.single_agent_vec_env("router", overrides=SHAPES[0], num_envs=4)
        venv.seed(seed)
        obs = [venv.reset()]
        rew = []
        for _ in range(_steps_per_episode(venv) + 2):
            o, r, _, _ = venv.step(np.full((4, 3), 0.5, np.float32))
            obs.append(o)
            rew.append(r)
        return np.stack(obs), np.stack(rew)

    a, b, c = episodes(2), episodes(2), episodes(3)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])

    def ppo() -> tuple[int, list[torch.Tensor]]:
        venv = marl_uav.single_agent_vec_env("router", overrides=SHAPES[0], num_envs=16)
        model = PPO("MlpPolicy", venv, seed=0, n_steps=8, batch_size=64, n_epochs=2, verbose=0)
        model.learn(total_timesteps=256)
        return model.num_timesteps, [p.detach().clone() for p in model.policy.parameters()]

    (n1, p1), (n2, p2) = ppo(), ppo()
    assert n1 == n2 == 256
    assert all(torch.equal(x, y) for x, y in zip(p1, p2))  # same seed, same training


def test_bad_actions_and_arguments_are_refused_and_change_nothing() -> None:
    venv = marl_uav.single_agent_vec_env("router", overrides=SHAPES[0], num_envs=2)
    venv.seed(0)
    venv.reset()
    slot = venv.state.slot
    for bad in (
        np.full((2, 3), 1.5, np.float32),  # outside Box(-1, 1)
        np.full((2, 3), np.nan, np.float32),
        np.zeros((3, 3), np.float32),  # one row per env
        np.zeros((2, 2), np.float32),
    ):
        with pytest.raises(ValueError, match=r"router: expected 2 rows of an action in Box\(-1.0, 1.0"):
            venv.step(bad)
        assert venv.state.slot == slot and not venv.state.selected_BK.any()
    ex = marl_uav.single_agent_vec_env("experts", overrides=SHAPES[0], num_envs=2)
    ex.reset()
    for bad in (np.full((2, 3), 9), np.full((2, 3), 1.0)):  # out of Ω; a float index is not truncated
        with pytest.raises(ValueError, match=r"experts: expected 2 rows of an action in MultiDiscrete"):
            ex.step(bad)
    with pytest.raises(ValueError, match="num_envs: expected a positive integer"):
        marl_uav.single_agent_vec_env("router", overrides=S, num_envs=0)
    with pytest.raises(ValueError, match="agent: expected one of"):
        marl_uav.single_agent_vec_env("expert_0", overrides=S)
    with pytest.raises(ValueError, match="others: expected a ComposedTeam"):
        marl_uav.single_agent_vec_env("router", others=object(), overrides=S)
    venv.set_options({"x": 1})
    with pytest.raises(ValueError, match="reset: options are not used"):
        venv.reset()
    venv.set_options(None)
    venv.seed(-1)
    with pytest.raises(ValueError, match="reset: env 0: seed must be a non-negative integer"):
        venv.reset()


def test_bench_section_measures_both_paths() -> None:
    pytest.importorskip("supersuit")
    from marl_uav.tools import bench

    rows = bench.run(bench.BenchOptions(quick=True), ["sb3"])
    names = [r.name for r in rows]
    assert any("SuperSuit" in n for n in names) and any("B=16" in n for n in names)
    assert all(r.value > 0 for r in rows)


def test_sb3_router_recipe_through_the_native_vecenv() -> None:
    from examples import sb3_router

    out = sb3_router.main(steps=256, seed=0, overrides=SHAPES[0], eval_episodes=8, num_envs=16)
    assert out["timesteps"] >= 256 and out["model"].n_envs == 16
    assert set(out["accuracy"]) == {"sb3_router", "others"}
    assert all(0.0 <= a <= 1.0 for a in out["accuracy"].values())


def test_the_sb3_figures_in_the_docs_are_the_committed_bench() -> None:
    """docs/ecosystem.md quotes `sb3_markdown` of docs/results/bench_sb3.json (what `marl-uav bench
    --section sb3 --json …` wrote; `python -m marl_uav.tools.bench` rewrites the block), perf_sb3.md
    is its page, and the measured router steps/s of the native VecEnv at B = 16 is ≥ 10× SuperSuit's."""
    import json
    from pathlib import Path

    from marl_uav.tools.bench import SB3_DOC_MARKERS, perf_markdown, sb3_markdown

    docs = Path(__file__).resolve().parents[1] / "docs"
    payload = json.loads((docs / "results" / "bench_sb3.json").read_text())
    assert "--section sb3" in payload["command"] and payload["machine"]["cpu_model"]
    begin, end = SB3_DOC_MARKERS
    block = (docs / "ecosystem.md").read_text().split(begin, 1)[1].split(end, 1)[0]
    assert block.strip() == sb3_markdown(payload)
    assert (docs / "results" / "perf_sb3.md").read_text() == perf_markdown(payload, json_name="bench_sb3.json")
    ratio = {r["name"]: r["value"] for r in payload["rows"]}["ratio native B=16 / SuperSuit (router steps/s)"]
    assert ratio >= 10, ratio


def test_the_docs_snippet_runs() -> None:
    """docs/ecosystem.md's native-VecEnv example, as written but for the budget (and the synthetic table)."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "ecosystem.md").read_text()
    section = text.split("## SB3 natively", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, flags=re.S).group(1)
    assert "single_agent_vec_env" in code and ".learn(20_000)" in code
    code = code.replace(".learn(20_000)", ".learn(256)").replace("num_envs=16)", f"num_envs=16, overrides={S!r})")
    scope: dict = {}
    exec(compile(code, "docs/ecosystem.md", "exec"), scope)  # noqa: S102 - our own docs
    assert scope["model"].num_timesteps >= 256

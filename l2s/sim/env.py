"""Gymnasium environment around the closed loop, and a batched form for training.

Action: the goal g = (d, s_dot, tau) in the paper's domain (float32 Box). The planner runs the
configured setting around it (RL: the proposal is the only candidate; RL1-3: its
neighbourhood; B settings ignore the action). Observation: the structured observation of
observation.py as a Dict of fixed-size arrays with masks. Reward and termination as in
episode.py; the time limit truncates.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from l2s.core.action import ACTION_HIGH, ACTION_LOW
from l2s.core.setting import needs_goal
from l2s.core.observation_spec import CLIP, MASK_DTYPE, ObservationSpec
from l2s.planner.planner import Planner
from l2s.sim import observation as om
from l2s.sim.episode import Episode, EpisodeConfig
from l2s.sim.generator import generate_scenario
from l2s.sim.scenario import Scenario


def observation_space(spec: ObservationSpec = om.SPEC) -> spaces.Dict:
    """Features as Boxes in [-CLIP, CLIP], masks as MultiBinary, shapes from the spec."""
    return spaces.Dict({
        key: spaces.MultiBinary(shape[0]) if dtype == MASK_DTYPE
        else spaces.Box(-CLIP, CLIP, shape=shape, dtype=dtype)
        for key, (shape, dtype) in spec.fields().items()})


def training_config(setting: str = "RL", agent_domain: str = "scene") -> EpisodeConfig:
    """The environment's default: an infeasible proposal costs -1 (the paper's "error"
    reward) and the planner's uniform fallback drives that cycle, so episodes continue and
    the agent also sees the later, evasive part of every scenario. On real CommonRoad files
    the agent proposes in the scene's domain unless `agent_domain` says "paper" (generated
    scenarios have only the paper's)."""
    return EpisodeConfig(setting=setting, fallback_penalty=1.0, agent_domain=agent_domain)


class L2SEnv(gym.Env):
    """One environment. Scenarios come from `scenarios` (a list, sampled by the env's
    generator) or are generated on the fly from `suite` with indices drawn from it.
    Without `config` it uses `training_config` (no uniform fallback)."""

    metadata = {"render_modes": []}

    def __init__(self, suite: str = "train", seed: int = 0, setting: str = "RL",
                 scenarios: list[Scenario] | None = None, config: EpisodeConfig | None = None,
                 planner: Planner | None = None, index_range: int = 1_000_000):
        super().__init__()
        base = config or training_config(setting)
        self.config = EpisodeConfig(setting=setting, replan_steps=base.replan_steps,
                                    tracking=base.tracking, planner=base.planner,
                                    fallback_penalty=base.fallback_penalty,
                                    agent_domain=base.agent_domain).validate()
        self.needs_goal = needs_goal(setting)
        self.planner = planner or Planner(self.config.planner)
        self.suite, self.suite_seed = suite, int(seed)
        self.scenarios = scenarios
        self.index_range = index_range
        self.observation_space = observation_space()
        self.action_space = spaces.Box(ACTION_LOW.astype(np.float32),
                                       ACTION_HIGH.astype(np.float32), dtype=np.float32)
        self.episode: Episode | None = None

    def _next_scenario(self) -> Scenario:
        if self.scenarios:
            return self.scenarios[int(self.np_random.integers(len(self.scenarios)))]
        index = int(self.np_random.integers(self.index_range))
        return generate_scenario(self.suite, self.suite_seed, index)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        scenario = (options or {}).get("scenario") or self._next_scenario()
        rng = np.random.default_rng(int(self.np_random.integers(2 ** 31)))
        self.episode = Episode(scenario, self.config, self.planner, rng)
        return self.episode.observation(), {"scenario": scenario.name}

    def step(self, action):
        if self.episode is None:
            raise RuntimeError("call reset() before step()")
        goal = np.clip(np.asarray(action, dtype=float), ACTION_LOW, ACTION_HIGH)
        goal = goal if self.needs_goal else None
        reward, terminated, truncated, info = self.episode.run_cycle(goal)
        return self.episode.observation(), reward, terminated, truncated, info


class BatchedEnv:
    """N environments stepped together with same-step auto-reset: a finished env's final
    observation and outcome are in `infos[i]["final_observation"]`/`["outcome"]` and its
    slot already holds the next episode's first observation."""

    def __init__(self, num_envs: int, suite: str = "train", seed: int = 0, setting: str = "RL",
                 config: EpisodeConfig | None = None, scenarios: list[Scenario] | None = None,
                 pools: list[list[Scenario]] | None = None):
        """`scenarios`: one list every environment samples from; `pools`: one list per
        environment instead (training mixes real CommonRoad files into some of them)."""
        if pools is not None and len(pools) != num_envs:
            raise ValueError(f"pools: one scenario list per environment ({num_envs}), "
                             f"got {len(pools)}")
        pools = pools or [scenarios] * num_envs
        self.envs = [L2SEnv(suite, seed, setting, pool, config) for pool in pools]
        self.num_envs = num_envs
        self.seed = seed

    def reset(self) -> dict[str, np.ndarray]:
        obs = [env.reset(seed=self.seed * 10007 + i)[0] for i, env in enumerate(self.envs)]
        return stack(obs)

    def step(self, actions: np.ndarray):
        obs, rewards, terms, truncs, infos = [], [], [], [], []
        for env, action in zip(self.envs, actions):
            o, r, te, tr, info = env.step(action)
            if te or tr:
                info = dict(info, final_observation=o)
                o, _ = env.reset()
            obs.append(o)
            rewards.append(r)
            terms.append(te)
            truncs.append(tr)
            infos.append(info)
        return (stack(obs), np.array(rewards, np.float32), np.array(terms), np.array(truncs),
                infos)


def stack(observations: list[dict]) -> dict[str, np.ndarray]:
    return {k: np.stack([o[k] for o in observations]) for k in observations[0]}

"""firefleet for learning: PettingZoo and Gymnasium environments over the simulator's own cores.

    import firefleet
    env = firefleet.parallel_env(scenario="hard-tanks-small", seed=1)   # PettingZoo ParallelEnv
    g = firefleet.gym_env(scenario="hard-tanks-small", seed=1)          # Gymnasium Env
    v = firefleet.vector_env(8, scenario="hard-tanks-small")            # n worlds, Rust threads

An episode is a `firefleet run --transport inproc` of the scenario whose agents answer with
the actions given: the same tick driver, slot table, fault plan and radio, so the same seed
and actions give the same `trajectory_sha256` as `firefleet run` with the policy flown as
processes (examples/python/policy_agent.py). docs/learning.md gives the spaces, the reward,
the determinism rules and how to train, deploy and evaluate.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from . import _core
from ._core import (  # noqa: F401  (the observation layout, docs/learning.md §2)
    BASE_AT,
    FIRE_BINS,
    FIRE_EXTRA_AT,
    FIRE_MAP_AT,
    NEIGHBOUR_LEN,
    NEIGHBOURS,
    NEIGHBOURS_AT,
    OBS_LEN,
    OWN_LEN,
    Encoder,
)

DEFAULT_SCENARIO = "hard-tanks-small"

__all__ = [
    "OBS_LEN",
    "Encoder",
    "ParallelEnv",
    "GymEnv",
    "VectorEnv",
    "parallel_env",
    "gym_env",
    "vector_env",
]


def _reward_kwargs(reward: dict | None) -> dict:
    known = {"per_affected_cell", "per_suppressant_cell", "per_s", "fire_out", "per_front_m_s"}
    reward = dict(reward or {})
    unknown = set(reward) - known
    if unknown:
        raise ValueError(f"reward: unknown weights {sorted(unknown)} (known: {sorted(known)})")
    return {k: float(v) for k, v in reward.items()}


def _core_env(scenario, agents, duration_s, faults, reward) -> _core.CoreEnv:
    return _core.CoreEnv(
        str(scenario),
        agents=agents,
        duration_s=duration_s,
        faults=None if faults is None else str(faults),
        **_reward_kwargs(reward),
    )


class _Seeds:
    """reset(seed=None) takes the next seed: the constructor's first, then one more each
    episode; reset(seed=s) takes s and goes on from s + 1. Every episode is a seed."""

    def __init__(self, seed: int):
        self.next = int(seed)

    def take(self, seed: int | None) -> int:
        s = self.next if seed is None else int(seed)
        if not 0 <= s < 2**64:
            raise ValueError(f"seed {s}: between 0 and 2^64 - 1")
        self.next = (s + 1) % 2**64
        return s


def _spaces(core):
    from gymnasium import spaces

    lim = float(core.action_limit_mps2)
    obs = spaces.Box(-np.inf, np.inf, shape=(OBS_LEN,), dtype=np.float32)
    act = spaces.Box(-lim, lim, shape=(2,), dtype=np.float32)
    return obs, act


try:
    from pettingzoo import ParallelEnv as _PZParallel
except ImportError:  # pragma: no cover - pettingzoo is a dependency of the package
    _PZParallel = object


class ParallelEnv(_PZParallel):
    """The PettingZoo parallel environment: one agent per UAV (`uav_0` … `uav_{N-1}`).

    Observation per agent: float32 (OBS_LEN,), what its process would observe, encoded
    (docs/learning.md §2). Action: float32 (2,), its commanded acceleration u in m/s², within
    the scenario's limit (scaled down to it beyond, as an agent process does). Reward: the
    team's, the same for every agent (§3). `terminated` when the fire is out, `truncated` at
    the duration (or when a world fault ends the run); then `agents` is empty.
    """

    metadata = {"name": "firefleet_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, scenario: str = DEFAULT_SCENARIO, seed: int = 1, agents: int | None = None,
                 faults: str | None = None, duration_s: float | None = None,
                 reward: dict | None = None, expert: str | None = None):
        self.scenario = str(scenario)
        self._core = _core_env(scenario, agents, duration_s, faults, reward)
        if expert is not None:
            self._core.set_expert(str(expert))
        n = self._core.agents
        self.possible_agents = [f"uav_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._obs_space, self._act_space = _spaces(self._core)
        self._obs = np.zeros((n, OBS_LEN), dtype=np.float32)
        self._act = np.zeros((n, 2), dtype=np.float32)
        self._seeds = _Seeds(seed)
        self.render_mode = None

    def observation_space(self, agent):
        return self._obs_space

    def action_space(self, agent):
        return self._act_space

    @property
    def action_limit_mps2(self) -> float:
        return float(self._core.action_limit_mps2)

    def _observations(self) -> dict:
        self._core.observe(self._obs)
        return {a: self._obs[i].copy() for i, a in enumerate(self.possible_agents)}

    def _infos(self) -> dict:
        alive = self._core.alive()
        return {a: {"alive": bool(alive[i])} for i, a in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict | None = None):
        self._core.reset(self._seeds.take(seed))
        self.agents = list(self.possible_agents)
        return self._observations(), self._infos()

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("the episode is over: call reset()")
        # An agent left out commands zero acceleration.
        self._act.fill(0.0)
        for a, u in actions.items():
            if a not in self._index:
                raise KeyError(f"unknown agent {a!r}")
            self._act[self._index[a]] = np.asarray(u, dtype=np.float32).reshape(2)
        reward, terminated, truncated = self._core.step(self._act)
        obs = self._observations()
        infos = self._infos()
        agents = self.agents
        rewards = {a: float(reward) for a in agents}
        terms = {a: bool(terminated) for a in agents}
        truncs = {a: bool(truncated) for a in agents}
        if terminated or truncated:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def expert_actions(self) -> dict:
        """What the teacher law (`expert=` of the constructor, a built-in law) would command
        this tick, per agent, from the same observations; once per tick, before `step`."""
        u = np.zeros((len(self.possible_agents), 2), dtype=np.float32)
        self._core.expert(u)
        return {a: u[i] for i, a in enumerate(self.possible_agents)}

    def trajectory_sha256(self) -> str | None:
        """The episode's trajectory hash so far (summary.json's `trajectory_sha256`)."""
        return self._core.trajectory_sha256()

    def outcome(self) -> dict | None:
        """What summary.json would say of the episode (its world half)."""
        text = self._core.outcome_json()
        return None if text is None else json.loads(text)

    def scenario_json(self) -> str:
        """The resolved scenario, as an agent process receives it."""
        return self._core.scenario_json()

    def render(self):
        return None

    def close(self):
        pass


try:
    import gymnasium as _gym
    _GymBase = _gym.Env
except ImportError:  # pragma: no cover
    _GymBase = object


class GymEnv(_GymBase):
    """The Gymnasium environment for one shared policy (parameter sharing): the observation is
    every agent's vector stacked, float32 (N, OBS_LEN); the action every agent's u, float32
    (N, 2); the reward the team's. Apply one policy row by row to share its parameters."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: str = DEFAULT_SCENARIO, seed: int = 1, agents: int | None = None,
                 faults: str | None = None, duration_s: float | None = None,
                 reward: dict | None = None):
        from gymnasium import spaces

        self.scenario = str(scenario)
        self._core = _core_env(scenario, agents, duration_s, faults, reward)
        n = self._core.agents
        lim = float(self._core.action_limit_mps2)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(n, OBS_LEN), dtype=np.float32)
        self.action_space = spaces.Box(-lim, lim, shape=(n, 2), dtype=np.float32)
        self._obs = np.zeros((n, OBS_LEN), dtype=np.float32)
        self._seeds = _Seeds(seed)
        self._over = True
        self.render_mode = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._core.reset(self._seeds.take(seed))
        self._over = False
        self._core.observe(self._obs)
        return self._obs.copy(), {"alive": np.array(self._core.alive())}

    def step(self, action):
        if self._over:
            raise RuntimeError("the episode is over: call reset()")
        a = np.ascontiguousarray(action, dtype=np.float32).reshape(self._obs.shape[0], 2)
        reward, terminated, truncated = self._core.step(a)
        self._over = terminated or truncated
        self._core.observe(self._obs)
        return self._obs.copy(), float(reward), bool(terminated), bool(truncated), {
            "alive": np.array(self._core.alive())
        }

    def trajectory_sha256(self) -> str | None:
        return self._core.trajectory_sha256()

    def outcome(self) -> dict | None:
        text = self._core.outcome_json()
        return None if text is None else json.loads(text)

    def render(self):
        return None


class VectorEnv:
    """n environments stepped together on Rust threads, the GIL released: stacked arrays in
    and out, no per-agent Python objects.

        v = firefleet.vector_env(8, scenario="hard-tanks-small")
        obs = v.reset(seeds=range(8))           # float32 (n, N, OBS_LEN)
        obs, rew, term, trunc = v.step(actions) # actions float32 (n, N, 2); rew float64 (n,)

    An environment whose episode is over stays over (reward 0, its last observation) until the
    next reset: an episode per seed, as evolution strategies and evaluation want.
    """

    def __init__(self, n: int, scenario: str = DEFAULT_SCENARIO, agents: int | None = None,
                 faults: str | None = None, duration_s: float | None = None,
                 reward: dict | None = None, threads: int | None = None,
                 expert: str | None = None):
        self._core = _core.CoreVecEnv(
            int(n), str(scenario), agents=agents, duration_s=duration_s,
            faults=None if faults is None else str(faults), threads=threads,
            **_reward_kwargs(reward),
        )
        if expert is not None:
            self._core.set_expert(str(expert))
        self.n = self._core.n
        self.agents = self._core.agents
        self.action_limit_mps2 = float(self._core.action_limit_mps2)
        self._obs = np.zeros((self.n, self.agents, OBS_LEN), dtype=np.float32)
        self._rew = np.zeros(self.n, dtype=np.float64)
        self._term = np.zeros(self.n, dtype=np.uint8)
        self._trunc = np.zeros(self.n, dtype=np.uint8)

    def reset(self, seeds) -> np.ndarray:
        seeds = [int(s) for s in seeds]
        if len(seeds) != self.n:
            raise ValueError(f"{len(seeds)} seeds for {self.n} environments")
        self._core.reset(seeds)
        self._core.observe(self._obs)
        return self._obs

    def step(self, actions):
        a = np.ascontiguousarray(actions, dtype=np.float32)
        if a.shape != (self.n, self.agents, 2):
            raise ValueError(f"actions of shape {a.shape}, expected {(self.n, self.agents, 2)}")
        self._core.step(a, self._rew, self._term, self._trunc)
        self._core.observe(self._obs)
        return self._obs, self._rew, self._term.astype(bool), self._trunc.astype(bool)

    def expert_actions(self) -> np.ndarray:
        """The teacher law's commands (`expert=`), float32 (n, N, 2); once per tick, before
        `step` (zeros for an environment whose episode is over)."""
        u = np.zeros((self.n, self.agents, 2), dtype=np.float32)
        self._core.expert(u)
        return u

    def trajectory_sha256(self) -> list:
        return self._core.trajectory_sha256()

    def outcomes(self) -> list:
        return [None if t is None else json.loads(t) for t in self._core.outcome_json()]


def parallel_env(scenario: str = DEFAULT_SCENARIO, seed: int = 1, agents: int | None = None,
                 faults: str | None = None, **kw: Any) -> ParallelEnv:
    """The PettingZoo ParallelEnv of `scenario` (a preset name or a scenario file)."""
    return ParallelEnv(scenario=scenario, seed=seed, agents=agents, faults=faults, **kw)


def gym_env(scenario: str = DEFAULT_SCENARIO, seed: int = 1, agents: int | None = None,
            faults: str | None = None, **kw: Any) -> GymEnv:
    """The Gymnasium Env of `scenario` for one shared policy (same arguments as parallel_env)."""
    return GymEnv(scenario=scenario, seed=seed, agents=agents, faults=faults, **kw)


def vector_env(n: int, scenario: str = DEFAULT_SCENARIO, agents: int | None = None,
               faults: str | None = None, **kw: Any) -> VectorEnv:
    """n environments of `scenario` stepped together on Rust threads."""
    return VectorEnv(n, scenario=scenario, agents=agents, faults=faults, **kw)

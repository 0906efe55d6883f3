"""A small policy a UAV flies: a two-layer network from one agent's observation vector to a
wanted velocity, flown by a velocity loop (docs/learning.md §5).

    u = gain_per_s · V · (tanh(W2 · tanh(W1 · o + b1) + b2) − v / V)

with V the vehicle's speed limit and v / V the agent's own velocity as the observation holds
it (entries 2 and 3). The same `act` runs in training (over the environment) and in the
deployed process (examples/python/policy_agent.py), on one agent's float32 vector at a
time in float64, so both compute the same command bit for bit. Saved as .npz: the weights
and a JSON header (obs_len, hidden, speed_mps, gain_per_s).
"""

from __future__ import annotations

import json

import numpy as np

#: The velocity loop's gain (1/s): how hard a UAV pulls toward the wanted velocity.
DEFAULT_GAIN_PER_S = 2.0


def velocity_blind(obs: np.ndarray) -> np.ndarray:
    """The network's input: the observation without the agent's own velocity (entries 2, 3)
    and the neighbours' velocities relative to it. The wanted velocity is the network's to
    choose from where things are; given the current velocity, an imitating network learns
    the shortcut "keep flying as now", which never turns (the velocity loop still sees v)."""
    from . import NEIGHBOUR_LEN, NEIGHBOURS, NEIGHBOURS_AT

    x = np.array(obs, dtype=np.float64)
    x[..., 2:4] = 0.0
    for k in range(NEIGHBOURS):
        at = NEIGHBOURS_AT + k * NEIGHBOUR_LEN
        x[..., at + 2:at + 4] = 0.0
    return x


class Policy:
    def __init__(self, obs_len: int, hidden: int, speed_mps: float,
                 gain_per_s: float = DEFAULT_GAIN_PER_S, params: np.ndarray | None = None):
        self.obs_len, self.hidden = int(obs_len), int(hidden)
        self.speed_mps, self.gain_per_s = float(speed_mps), float(gain_per_s)
        n = self.size()
        p = np.zeros(n) if params is None else np.asarray(params, dtype=np.float64)
        if p.shape != (n,):
            raise ValueError(f"params: {p.shape}, expected ({n},)")
        self.set_params(p)

    def size(self) -> int:
        """Number of parameters."""
        return self.hidden * self.obs_len + self.hidden + 2 * self.hidden + 2

    def set_params(self, p: np.ndarray) -> None:
        h, d = self.hidden, self.obs_len
        p = np.asarray(p, dtype=np.float64)
        self.params = p.copy()
        i = 0
        self.w1 = p[i:i + h * d].reshape(h, d); i += h * d
        self.b1 = p[i:i + h]; i += h
        self.w2 = p[i:i + 2 * h].reshape(2, h); i += 2 * h
        self.b2 = p[i:i + 2]

    def act(self, obs: np.ndarray) -> tuple[float, float]:
        """One agent's command (ux, uy) in m/s² from its observation vector, rounded to
        float32: the action space's type, which the environment's actions go through, so the
        process sends exactly what the environment flew."""
        o = np.asarray(obs, dtype=np.float64)
        x = velocity_blind(o)
        z = np.tanh(self.w2 @ np.tanh(self.w1 @ x + self.b1) + self.b2)
        k = self.gain_per_s * self.speed_mps
        u = np.array([k * (z[0] - o[2]), k * (z[1] - o[3])], dtype=np.float32)
        return float(u[0]), float(u[1])

    def act_all(self, obs: np.ndarray) -> np.ndarray:
        """Every agent's command, float32 (N, 2), agent by agent (one vector at a time, as
        the process does: a batched product may round differently)."""
        return np.array([self.act(o) for o in obs], dtype=np.float32)

    def save(self, path: str) -> None:
        header = {"kind": "firefleet.policy.v2", "obs_len": self.obs_len, "hidden": self.hidden,
                  "speed_mps": self.speed_mps, "gain_per_s": self.gain_per_s}
        with open(path, "wb") as f:
            np.savez(f, params=self.params, header=np.array(json.dumps(header)))

    @staticmethod
    def load(path: str) -> "Policy":
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            if header.get("kind") != "firefleet.policy.v2":
                raise ValueError(f"{path}: not a firefleet policy file")
            return Policy(header["obs_len"], header["hidden"], header["speed_mps"],
                          header["gain_per_s"], z["params"])


def act_batch(policy: Policy, obs: np.ndarray) -> np.ndarray:
    """Every row's command at once, float32 (..., 2): for training, where speed matters more
    than bits (a batched product may round differently from `act`, which deployment uses)."""
    o = np.asarray(obs, dtype=np.float64)
    x = velocity_blind(o)
    z = np.tanh(np.tanh(x @ policy.w1.T + policy.b1) @ policy.w2.T + policy.b2)
    k = policy.gain_per_s * policy.speed_mps
    return (k * (z - o[..., 2:4])).astype(np.float32)

"""Fly a learned policy as one firefleet UAV process (docs/learning.md §6).

    firefleet run --preset hard-tanks-small --seed 3 \
        --agent-cmd "python3 examples/python/policy_agent.py policy.npz"

Each tick: the broadcast as this UAV observes it (firefleet_agent.py), encoded by the
firefleet package's own Encoder into the vector the policy saw in training, and the policy's
command sent back. With the same seed, the run's trajectory_sha256 is the one of the
environment's rollout of the same policy (firefleet.parallel_env, tests/learn.rs).

Needs the firefleet package (pip install ./python), the iceoryx2 bindings and numpy.
"""

import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import firefleet_agent as ff  # noqa: E402

import firefleet  # noqa: E402
from firefleet.policy import Policy  # noqa: E402

if len(sys.argv) != 2:
    print("usage: policy_agent.py POLICY.npz", file=sys.stderr)
    sys.exit(2)
try:
    policy = Policy.load(sys.argv[1])
except (OSError, ValueError, KeyError) as e:
    print(f"policy_agent: {sys.argv[1]}: {e}", file=sys.stderr)
    sys.exit(2)
if policy.obs_len != firefleet.OBS_LEN:
    print(f"policy_agent: {sys.argv[1]} reads {policy.obs_len} values, this firefleet encodes "
          f"{firefleet.OBS_LEN}", file=sys.stderr)
    sys.exit(2)

encoder = None
vec = np.zeros(firefleet.OBS_LEN, dtype=np.float32)


def control(obs):
    global encoder
    if encoder is None:
        encoder = firefleet.Encoder(json.dumps(obs.scenario))
    vehicles = np.ascontiguousarray(
        np.stack([obs.x, obs.y, obs.vx, obs.vy, obs.heading, obs.speed, obs.omega], axis=1),
        dtype=np.float64)
    left, capacity = obs.tank if obs.tank is not None else (0, 0)
    encoder.encode(obs.id, obs.tick, obs.sim_time_s, vehicles,
                   np.ascontiguousarray(obs.alive, dtype=np.uint8),
                   np.ascontiguousarray(obs.age_ticks, dtype=np.uint32),
                   np.ascontiguousarray(obs.cells_ix, dtype=np.uint32),
                   int(left), int(capacity), vec)
    return policy.act(vec)


ff.run(control)

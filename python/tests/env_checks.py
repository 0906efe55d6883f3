"""The environment's own checks (run by tests/learn.rs in a venv with the package installed).

    python env_checks.py OUT_DIR FAULTS_TOML

Each check says what it proves; a failing one raises. Writes OUT_DIR/policy.npz and
OUT_DIR/rollouts.json (the env's trajectory hashes of the policy for the process runs to
match) and prints one line per check.
"""

import json
import os
import sys
import warnings

import numpy as np
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import firefleet
from firefleet.policy import Policy

out_dir, faults = sys.argv[1], sys.argv[2]
SC = "hard-tanks-small"
DURATION_S = 20.0
warnings.filterwarnings("ignore", message=".*Box observation space.*")


def ok(what):
    print(f"ok: {what}", flush=True)


# 1. The two API checkers pass.
parallel_api_test(firefleet.parallel_env(scenario=SC, seed=1, duration_s=DURATION_S), num_cycles=100)
check_env(firefleet.gym_env(scenario=SC, seed=1, duration_s=DURATION_S), skip_render_check=True)
ok("pettingzoo parallel_api_test and gymnasium check_env")

# 2. Spaces: the documented shapes and the scenario's limit.
e = firefleet.parallel_env(scenario=SC, seed=1, duration_s=DURATION_S)
assert e.observation_space("uav_0").shape == (firefleet.OBS_LEN,)
assert e.action_space("uav_0").shape == (2,) and e.action_space("uav_0").dtype == np.float32
assert len(e.possible_agents) == 8
ok(f"spaces: observation ({firefleet.OBS_LEN},), action (2,) float32, 8 agents")


def rollout(env, policy, seed):
    obs, _ = env.reset(seed=seed)
    total, steps = 0.0, 0
    while env.agents:
        o = np.stack([obs[a] for a in env.possible_agents])
        u = policy.act_all(o)
        obs, rew, term, trunc, info = env.step({a: u[i] for i, a in enumerate(env.possible_agents)})
        total += rew["uav_0"]
        steps += 1
    return env.trajectory_sha256(), total, steps, info


rng = np.random.default_rng(11)
shape = Policy(firefleet.OBS_LEN, 16, 3.0)
policy = Policy(firefleet.OBS_LEN, 16, 3.0, params=rng.normal(0.0, 0.3, shape.size()))
policy.save(os.path.join(out_dir, "policy.npz"))

# 3. Determinism: the same seed and actions, the same hash and reward; another seed differs.
h1, r1, n1, _ = rollout(firefleet.parallel_env(scenario=SC, seed=3, duration_s=DURATION_S), policy, 3)
h2, r2, _, _ = rollout(firefleet.parallel_env(scenario=SC, seed=3, duration_s=DURATION_S), policy, 3)
h3, _, _, _ = rollout(firefleet.parallel_env(scenario=SC, seed=4, duration_s=DURATION_S), policy, 4)
assert (h1, r1) == (h2, r2), "same seed and actions, different episode"
assert h1 != h3, "seeds 3 and 4 gave the same trajectory"
assert n1 == round(DURATION_S / 0.1), n1
ok(f"deterministic: seed 3 twice {h1[:12]}, seed 4 {h3[:12]}, {n1} steps")

# 4. A fault plan applies in the env: kills fly the failsafe (alive False), radio faults
# change what agents hear, so the trajectory.
fe = firefleet.parallel_env(scenario=SC, seed=3, duration_s=DURATION_S, faults=faults)
hf, _, _, info = rollout(fe, policy, 3)
assert hf != h1, "the fault plan changed nothing"
assert info["uav_1"]["alive"] is False, "agent 1 was killed and not restarted"
assert fe.outcome()["comm"]["dropped"] > 0, fe.outcome()["comm"]
ok(f"faults: hash {hf[:12]}, agent 1 on the failsafe, {fe.outcome()['comm']['dropped']} messages dropped")

# 5. A NaN command is refused and counted, never integrated.
ne = firefleet.parallel_env(scenario=SC, seed=3, duration_s=1.0)
obs, _ = ne.reset(seed=3)
while ne.agents:
    acts = {a: np.zeros(2, np.float32) for a in ne.agents}
    acts["uav_2"] = np.array([np.nan, 0.0], np.float32)
    obs, *_ = ne.step(acts)
o = ne.outcome()
assert o["rejected_commands"] >= 1, o
assert all(np.isfinite(v).all() for v in obs.values())
ok(f"NaN refused: {o['rejected_commands']} commands rejected, observations finite")

# 6. The vector env steps the same episodes as single envs, seed by seed.
seeds = [3, 4, 5, 6]
v = firefleet.vector_env(len(seeds), scenario=SC, duration_s=DURATION_S, threads=2)
obs = v.reset(seeds)
done = np.zeros(len(seeds), bool)
while not done.all():
    acts = np.stack([policy.act_all(obs[i]) for i in range(len(seeds))])
    obs, rew, term, trunc = v.step(acts)
    done |= term | trunc
vh = v.trajectory_sha256()
assert vh[0] == h1 and vh[1] == h3, (vh, h1, h3)
ok(f"vector env: 4 envs on 2 threads, seeds 3 and 4 as the single env ({vh[0][:12]}, {vh[1][:12]})")

# 7. Bad arguments are clear errors.
for kw, needle in [({"scenario": "no-such-preset"}, "unknown preset"),
                   ({"scenario": SC, "agents": 0}, "agents"),
                   ({"scenario": SC, "reward": {"typo": 1.0}}, "unknown weights")]:
    try:
        firefleet.parallel_env(**kw)
    except ValueError as err:
        assert needle in str(err), (kw, err)
    else:
        raise AssertionError(f"{kw} was accepted")
ok("bad arguments: unknown preset, 0 agents, unknown reward weight")

# 8. The learning curve the training examples write is a well-formed SVG with round ticks.
import xml.etree.ElementTree as ET  # noqa: E402

from firefleet.curve import nice_ticks, write_svg  # noqa: E402

svg = os.path.join(out_dir, "curve.svg")
write_svg(svg, [0, 1, 2], {"learner": [12142, 10940, 9530]}, "t", "round", "cells",
          {"paper": 13907})
assert ET.parse(svg).getroot().tag.endswith("svg")
assert nice_ticks(0, 15297) == [0, 5000, 10000, 15000], nice_ticks(0, 15297)
ok("learning curve: SVG parses, ticks 0, 5000, 10000, 15000")

with open(os.path.join(out_dir, "rollouts.json"), "w") as f:
    json.dump({"seed3": h1, "seed3_faults": hf, "duration_s": DURATION_S}, f)

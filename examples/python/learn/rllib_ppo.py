"""Train a shared PPO policy on firefleet with Ray RLlib (docs/learning.md §5): the scale-out
path when one machine is not enough (point `ray.init` at a cluster; every env runner builds
its own environments).

    python examples/python/learn/rllib_ppo.py --iterations 20 [--scenario hard-tanks-small]
        [--duration-s 60] [--runners 1] [--address auto]

The environment is `firefleet.parallel_env` under RLlib's own `ParallelPettingZooEnv`
wrapper; every UAV maps to one shared policy (parameter sharing). Needs `ray[rllib]` and
torch besides the firefleet package. Prints one line per iteration (mean episode return,
env steps sampled) and saves a checkpoint with --checkpoint DIR.
"""

import argparse
import sys


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="hard-tanks-small")
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--runners", type=int, default=1, help="RLlib env runners (processes)")
    ap.add_argument("--batch", type=int, default=4000, help="train batch size (agent steps)")
    ap.add_argument("--address", default=None, help="a Ray cluster to join (default: local)")
    ap.add_argument("--checkpoint", default=None)
    a = ap.parse_args()

    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    import firefleet

    def make(cfg):
        return ParallelPettingZooEnv(firefleet.parallel_env(
            scenario=cfg["scenario"], seed=int(cfg.get("seed", 10000)),
            duration_s=cfg["duration_s"]))

    ray.init(address=a.address, include_dashboard=False, log_to_driver=False,
             num_cpus=None if a.address else max(2, a.runners + 1))
    register_env("firefleet", make)
    config = (
        PPOConfig()
        .environment("firefleet", env_config={"scenario": a.scenario,
                                               "duration_s": a.duration_s})
        .multi_agent(policies={"shared"},
                     policy_mapping_fn=lambda agent_id, *args, **kw: "shared")
        .env_runners(num_env_runners=a.runners, num_cpus_per_env_runner=1)
        .training(train_batch_size_per_learner=a.batch, minibatch_size=min(512, a.batch),
                  num_epochs=2, lr=3e-4)
    )
    algo = config.build_algo()
    for i in range(a.iterations):
        r = algo.train()
        runners = r.get("env_runners", {})
        ret = runners.get("episode_return_mean", float("nan"))
        steps = r.get("num_env_steps_sampled_lifetime", runners.get("num_env_steps_sampled_lifetime"))
        print(f"iteration {i + 1}: episode return mean {ret:.3f}, env steps {steps}", flush=True)
    if a.checkpoint:
        algo.save(a.checkpoint)
        print(f"checkpoint in {a.checkpoint}")
    algo.stop()
    ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

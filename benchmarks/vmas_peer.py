"""The peer of the batched env's speed target: VMAS's `navigation` scenario on the CPU.

    python -m benchmarks.vmas_peer                       # 1,024 envs x 10 agents, one thread
    python -m benchmarks.vmas_peer --envs 256 --steps 50

Issue 13 asks the batched env with admission messages and joins/leaves for >= 4x VMAS's
`navigation` (1,024 envs x 10 agents, CPU, one core). `benchmarks.batched_env --vmas` runs this
beside the batched env in one process, alternating, so both see the same machine load. Agents
take uniform random actions in [-1, 1] (drawn before the timed steps, as the batched benchmark's
reference policy is timed inside its steps: here the peer gets its actions for free), and an env
whose episode is done is reset (`reset_at`), as VMAS's own training loops do. Needs the `bench`
extra (vmas, which needs torch).
"""

from __future__ import annotations

import argparse
import time

N_ENVS = 1024
N_AGENTS = 10
SCENARIO = "navigation"


class VmasNavigation:
    """VMAS `navigation`, `n_envs` x `n_agents`, on the CPU with one torch thread."""

    def __init__(self, n_envs: int = N_ENVS, n_agents: int = N_AGENTS, seed: int = 0,
                 pool: int = 16) -> None:
        import torch
        import vmas

        torch.set_num_threads(1)
        self.n_envs, self.n_agents = int(n_envs), int(n_agents)
        self.env = vmas.make_env(SCENARIO, num_envs=self.n_envs, device="cpu",
                                 continuous_actions=True, n_agents=self.n_agents, seed=seed)
        self.env.reset()
        gen = torch.Generator().manual_seed(seed)
        # a pool of action sets, cycled: drawing them is not part of the env's step
        self._actions = [[torch.rand(self.n_envs, 2, generator=gen) * 2 - 1
                          for _ in range(self.n_agents)] for _ in range(pool)]
        self._i = 0

    def run(self, steps: int) -> float:
        """Step `steps` times; returns the seconds it took."""
        t0 = time.perf_counter()
        for _ in range(steps):
            acts = self._actions[self._i % len(self._actions)]
            self._i += 1
            done = self.env.step(acts)[2]
            if done.any():
                for i in done.nonzero().flatten().tolist():
                    self.env.reset_at(i)
        return time.perf_counter() - t0

    def agent_steps_per_s(self, steps: int) -> float:
        return self.n_envs * self.n_agents * steps / self.run(steps)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--envs", type=int, default=N_ENVS)
    p.add_argument("--agents", type=int, default=N_AGENTS)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args(argv)
    peer = VmasNavigation(a.envs, a.agents)
    peer.run(5)  # warm-up
    rates = [peer.agent_steps_per_s(a.steps) for _ in range(a.repeats)]
    print(f"VMAS {SCENARIO}, {a.envs} envs x {a.agents} agents, CPU, 1 thread: "
          + ", ".join(f"{r:,.0f}" for r in rates) + " agent-steps/s")


if __name__ == "__main__":
    main()

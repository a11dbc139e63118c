"""Train with `training.rllib_train` on a Ray cluster of two nodes, both on this machine.

    .venv-rllib/bin/python scripts/ray_two_nodes.py [--iterations 3] [--run-dir DIR] [--json OUT]

The nodes come from Ray's own multi-node test harness, `ray.cluster_utils.Cluster`: a head node
and one `add_node(...)`, each a separate raylet with one CPU and one unit of the custom resource
`curve_env_slot`. Every env runner needs one unit of it (`--runner-resource curve_env_slot=1`),
so two runners cannot share a node and one lands on each. The driver joins through the head's
GCS address (`--address`); each runner reports its node id, and the script exits 1 unless the
runners ran on both nodes and both sampled. Ray picks the machine's own interface address; no
other host is contacted. The nodes are shut down at the end, also after an error.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import tempfile
import time
from pathlib import Path

RESOURCE = "curve_env_slot"
"""custom resource each node offers once and each env runner needs once"""
NODE_ARGS = {"num_cpus": 1, "resources": {RESOURCE: 1}, "include_dashboard": False}
"""per node: one CPU (one env runner), one slot"""
TRAIN_ARGV = ["--robots", "2", "--max-cycles", "50", "--hp", "n_steps=200", "--hp", "batch_size=100",
              "--hp", "n_epochs=1", "--num-env-runners", "2", "--checkpoint-every", "0",
              "--runner-resource", f"{RESOURCE}=1", "--seed", "0"]
"""a small problem: 200 env steps per iteration, 100 from each runner"""


def run(iterations: int, run_dir: Path) -> dict:
    """Start the two nodes, train, shut the nodes down; the summary of where everything ran."""
    from ray.cluster_utils import Cluster

    from training import rllib_train

    t0 = time.time()
    cluster = Cluster(initialize_head=True, head_node_args=dict(NODE_ARGS))
    try:
        worker = cluster.add_node(**NODE_ARGS)
        cluster.wait_for_nodes()
        nodes = {cluster.head_node.node_id: "head", worker.node_id: "worker"}
        address = cluster.address
        started = time.time() - t0
        rllib_train.main([*TRAIN_ARGV, "--iterations", str(iterations), "--address", address,
                          "--run-dir", str(run_dir)])
    finally:
        cluster.shutdown()
    runners = json.loads((run_dir / "env_runners.json").read_text())
    for r in runners:
        r["node"] = nodes.get(r["node_id"], "unknown")
    with (run_dir / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    return {"address": address, "nodes": nodes, "runners": runners,
            "iterations": rows, "cluster_start_s": round(started, 1),
            "total_s": round(time.time() - t0, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--iterations", type=int, default=3, help="PPO iterations (default 3)")
    ap.add_argument("--run-dir", type=Path, default=None,
                    help="run directory (default: a new temporary one)")
    ap.add_argument("--json", type=Path, default=None, help="also write the summary here")
    args = ap.parse_args(argv)
    if args.iterations < 1:
        ap.error(f"--iterations must be >= 1, got {args.iterations}")
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    run_dir = args.run_dir or Path(tempfile.mkdtemp(prefix="ray_two_nodes_"))
    summary = run(args.iterations, run_dir)

    print(f"\ncluster at {summary['address']}: head {_short(summary['nodes'], 'head')}, "
          f"worker {_short(summary['nodes'], 'worker')} (started in {summary['cluster_start_s']} s)")
    for i, r in enumerate(summary["runners"]):
        print(f"env runner {i}: {r['node']} node {r['node_id'][:12]} ({r['node_ip']}), "
              f"pid {r['pid']}, {r['env_steps']} env steps")
    for row in summary["iterations"]:
        print(f"iteration {row['iteration']}: {row['time/total_timesteps']} env steps, "
              f"{row['robot_steps']} robot steps, {row['episodes']} episodes, {row['seconds']} s")
    print(f"total {summary['total_s']} s, run directory {run_dir}")
    if args.json:
        args.json.write_text(json.dumps(summary, indent=1))
    spread = {r["node"] for r in summary["runners"]} == {"head", "worker"}
    sampled = all(r["env_steps"] > 0 for r in summary["runners"])
    if not (spread and sampled):
        print("error: the env runners did not run and sample on both nodes", file=sys.stderr)
        return 1
    return 0


def _short(nodes: dict[str, str], role: str) -> str:
    return next(node_id[:12] for node_id, r in nodes.items() if r == role)


if __name__ == "__main__":
    sys.exit(main())

"""Helpers shared by the ROS tests: a tiny BPNN model, node command lines, a node with a client."""
from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Iterator

import numpy as np

from conftest import RUN_NAMESPACE, NodeProcess, start_node

#: A goal where the optimised plans beat the quintic under the coupled model too
#: (on [1.5, -1.0, 2.0] the PSO plan leaves the joint limits and the planner answers with qc).
GOAL = [1.0, 0.5, -1.0]
TINY_PSO = dict(particles=10, iterations=5, polish_iterations=0)


def make_tiny_model(path: Path) -> Path:
    """Train a tiny BPNN on a few tiny PSO results around GOAL (domain covers GOAL, T = 1 s)."""
    from flexarm_planner.physics.arm import default_arm
    from flexarm_planner.trainer.train import train_bpnn
    from flexarm_planner.planning.pso import PsoSettings, pso_search

    arm = default_arm()
    settings = PsoSettings(**TINY_PSO)
    starts, goals, durations, vias = [], [], [], []
    for i, (dg, T) in enumerate([((-0.2, -0.2, -0.2), 0.9), ((0.2, 0.2, 0.2), 1.1),
                                 ((0.2, -0.2, 0.1), 1.0), ((-0.1, 0.2, -0.2), 0.95)]):
        s = np.zeros((3, 3))
        g = np.zeros((3, 3))
        g[:, 0] = np.asarray(GOAL) + np.asarray(dg)
        res = pso_search(arm, s, g, T, settings, seed=i + 1)
        starts.append(s)
        goals.append(g)
        durations.append(T)
        vias.append(res.via_points)
    model, _ = train_bpnn(arm, np.array(starts), np.array(goals), np.array(durations),
                          np.array(vias), hidden=16, epochs=30, batch_size=4, seed=0)
    model.save(path)
    return path


def cli(*args: str) -> list[str]:
    """Arguments for NodeProcess / start_node: python -m flexarm_planner.cli ARGS."""
    return ["-m", "flexarm_planner.cli", *args]


#: the log line each node prints once it serves
READY = {"planner": "planner ready", "sim": "simulator ready"}


@contextlib.contextmanager
def node_and_client(command: str, *args: str, client_name: str, namespace: str = RUN_NAMESPACE,
                    start_timeout: float = 60.0, wait_timeout: float = 30.0,
                    **client_options) -> Iterator[tuple[NodeProcess, object]]:
    """``flexarm COMMAND ARGS`` (``planner`` or ``sim``) in its own process, remapped into
    ``namespace``, and a :class:`flexarm_planner.ros.client.SystemClient` named ``client_name``
    (``client_options`` passed on, e.g. ``retries``) in this one.  Yields (node, client) once the
    node logged READY[command] (within ``start_timeout`` s) and the client reaches it (that node
    only, within ``wait_timeout`` s); afterwards, or when either wait fails, closes the client and
    stops the node.  ARGS may hold a ``--ros-args`` section of their own."""
    from flexarm_planner.ros.client import SystemClient

    node = start_node(*cli(command, *args, "--ros-args", "-r", f"__ns:={namespace}"),
                      ready=READY[command], timeout=start_timeout)
    try:
        client = SystemClient(namespace=namespace, name=client_name, **client_options)
        try:
            client.wait_for_system(wait_timeout, planner=command == "planner",
                                   sim=command == "sim")
            yield node, client
        finally:
            client.close()
    finally:
        node.stop()


def knots_of(traj_msg) -> tuple[np.ndarray, np.ndarray]:
    from flexarm_planner.ros.conversions import trajectory_from_msg

    t = trajectory_from_msg(traj_msg)
    return t.knot_times, t.knots

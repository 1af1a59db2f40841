"""The node graph as data: which node publishes and subscribes which topic (no ROS imports).

Used by the nodes (how many peers each endpoint waits for before step 0), by the orchestrator
(what to start, what to report as missing) and by docs/node_graph.md. All nodes live in the
namespace :data:`NAMESPACE`, so their relative topic names resolve to the contract's names.
"""

from __future__ import annotations

from dataclasses import dataclass

from fish_msgs_py.topics import (
    ALL_TOPICS,
    CLOCK,
    CURRENT_HAT,
    CURRENT_TRUE,
    DIST_HAT,
    DIST_TRUE,
    FIN,
    POSE,
    REF_PHASE,
    REF_POSE,
    REF_TWIST,
    TWIST,
    WRENCH,
    TopicSpec,
)

#: Default namespace of every fish node: ``state/pose`` in it is ``/fish/state/pose``.
NAMESPACE = "fish"

#: Topics whose subscriptions a downstream node creates only once all its other endpoints are
#: matched (the plant's readiness test, see :func:`readers`).
STATE_TOPICS: tuple[TopicSpec, ...] = (POSE, TWIST)


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph.

    Attributes:
        name: node name (inside :data:`NAMESPACE`).
        executable: console script (``[project.scripts]``).
        module: ``python -m`` module with the same ``main``.
        publishes: topics it writes.
        subscribes: topics it reads.
        simulation_only: not part of a graph around the real fish.
        pose_inputs: topics it also reads when its law acts on the pose (the controller of a
            baseline law: issue-4 PID/SMC/MPC use position errors; the sliding mode does not).
    """

    name: str
    executable: str
    module: str
    publishes: tuple[TopicSpec, ...]
    subscribes: tuple[TopicSpec, ...]
    simulation_only: bool = False
    pose_inputs: tuple[TopicSpec, ...] = ()


PLANT = NodeSpec(
    "plant",
    "fish-plant",
    "fish_nodes.plant_node",
    publishes=(POSE, TWIST, CLOCK),
    subscribes=(FIN, DIST_TRUE, CURRENT_TRUE),
)
DISTURBANCE = NodeSpec(
    "disturbance",
    "fish-disturbance",
    "fish_nodes.disturbance_node",
    publishes=(DIST_TRUE, CURRENT_TRUE),
    subscribes=(POSE,),
    simulation_only=True,
)
OBSERVER = NodeSpec(
    "observer",
    "fish-observer",
    "fish_nodes.observer_node",
    publishes=(DIST_HAT,),
    subscribes=(TWIST, FIN),
)
GUIDANCE = NodeSpec(
    "guidance",
    "fish-guidance",
    "fish_nodes.guidance_node",
    publishes=(REF_POSE, REF_TWIST, CURRENT_HAT, REF_PHASE),
    subscribes=(POSE, TWIST, FIN, DIST_HAT),  # DIST_HAT: issue 10 hook (crab feedforward)
)
CONTROLLER = NodeSpec(
    "controller",
    "fish-controller",
    "fish_nodes.controller_node",
    publishes=(WRENCH, FIN),
    subscribes=(TWIST, REF_TWIST, DIST_HAT),
    pose_inputs=(POSE, REF_POSE, REF_PHASE, CURRENT_HAT),  # REF_PHASE: issue 9 (the reference
    # time); CURRENT_HAT: issue 10 (the one current estimate the dob_* baselines share)
)
RECORDER = NodeSpec(
    "recorder",
    "fish-record",
    "fish_nodes.recorder_node",
    publishes=(),
    subscribes=ALL_TOPICS,
)

#: The control graph in start order (the recorder is added by the orchestrator).
NODES: tuple[NodeSpec, ...] = (PLANT, DISTURBANCE, OBSERVER, GUIDANCE, CONTROLLER)
#: By name, recorder included.
BY_NAME: dict[str, NodeSpec] = {n.name: n for n in (*NODES, RECORDER)}


def members(*, recorder: bool, disturbance: bool) -> tuple[NodeSpec, ...]:
    """The nodes a graph holds: the control graph, with or without recorder and injector."""
    out = [n for n in NODES if disturbance or n is not DISTURBANCE]
    if recorder:
        out.append(RECORDER)
    return tuple(out)


def reads(node: NodeSpec, topic: TopicSpec, *, pose_controller: bool = False) -> bool:
    """Whether ``node`` subscribes ``topic`` (``pose_controller``: a baseline law runs)."""
    return topic in node.subscribes or (pose_controller and topic in node.pose_inputs)


def readers(
    topic: TopicSpec, *, recorder: bool, disturbance: bool, pose_controller: bool = False
) -> int:
    """How many subscriptions a writer of ``topic`` waits for before it publishes step 0."""
    return len(
        reader_names(
            topic, recorder=recorder, disturbance=disturbance, pose_controller=pose_controller
        )
    )


def reader_names(
    topic: TopicSpec, *, recorder: bool, disturbance: bool, pose_controller: bool = False
) -> list[str]:
    """Names of the nodes that subscribe ``topic``."""
    return [
        n.name
        for n in members(recorder=recorder, disturbance=disturbance)
        if reads(n, topic, pose_controller=pose_controller)
    ]


#: Besides each topic's writer, fish-run's own node (the recorder's process, the orchestrator)
#: publishes the neutral fin command when it stops a failed graph (docs/safety.md, rule O).
SAFETY_WRITERS: dict[str, tuple[str, ...]] = {FIN.name: (RECORDER.name,)}


def expected_writers(topic: TopicSpec) -> tuple[str, ...]:
    """Names of the nodes that may publish ``topic`` in one graph (the domain guard's rule)."""
    w = writer_of(topic)
    return ((w.name,) if w is not None else ()) + SAFETY_WRITERS.get(topic.name, ())


def writer_of(topic: TopicSpec) -> NodeSpec | None:
    """The node that publishes ``topic`` (every topic has exactly one writer)."""
    for n in NODES:
        if topic in n.publishes:
            return n
    return None


def relative_name(topic: TopicSpec, namespace: str = NAMESPACE) -> str:
    """The topic's name relative to ``namespace`` (absolute if it lies outside it)."""
    prefix = f"/{namespace.strip('/')}/"
    return topic.name[len(prefix) :] if topic.name.startswith(prefix) else topic.name


#: Lockstep: seconds without any new message before the orchestrator names the stalled node
#: and ends the run (``fish-run --stall-timeout``). Not from the paper: a lockstep step takes
#: ~1 ms of a 2-core machine's time, so 15 s is four orders of magnitude above a step and long
#: enough for a node's first import on a loaded machine (docs/node_graph.md).
LOCKSTEP_STALL_TIMEOUT = 15.0

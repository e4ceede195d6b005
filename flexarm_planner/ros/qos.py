"""The QoS of the PlanTrajectory service, shared by the planner node and every client.

Why not ``qos_profile_services_default`` (reliable, volatile, KEEP_LAST 10): with rmw_fastrtps
a service has ONE response writer and every client of the service has a response reader
matched to it, so every client receives every client's responses and drops the ones that are
not its own in ``rmw_take_response`` (ros2/rmw_fastrtps#559, ros2/rclcpp#2397).  With 8 busy
clients a client's reader gets ~8 responses per own request; when its process is descheduled
or busy (2 cores shared by a dozen processes) more than 10 of them queue up before it takes
them, and KEEP_LAST 10 replaces the oldest one, which is often its own.  The writer side has
the same bound: a response that was not yet acknowledged by a slow reader is dropped from the
writer history after 10 newer responses and cannot be repaired.  The request is planned, the
response is sent, and the client never sees it (docs/robustness.md has the measurements).

The fix is a history deep enough for any realistic burst, on both sides: ``SERVICE_DEPTH``
responses (and requests).  KEEP_LAST rather than KEEP_ALL so that a client that dies with
unacknowledged responses can never block the planner's writer.

No rclpy node machinery is needed here; only the QoS value types.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["SERVICE_DEPTH", "service_qos"]

#: History depth of the PlanTrajectory request and response readers/writers (server and
#: clients).  Responses are a few hundred bytes, so 1000 of them cost well under 1 MB.
SERVICE_DEPTH = 1000


def service_qos(depth: int = SERVICE_DEPTH) -> QoSProfile:
    """Reliable, volatile, KEEP_LAST ``depth`` (>= 1): the PlanTrajectory service QoS."""
    if int(depth) < 1:
        raise ValueError(f"service QoS depth must be >= 1, got {depth}")
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth),
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)

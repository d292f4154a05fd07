"""A :class:`mcl.ros2.node.NodeCore` on DDS: nav2_amcl's topics, QoS and services, and the
loop (the only part of the node that needs :mod:`mcl.ros2.transport`)."""

from __future__ import annotations

from collections.abc import Callable

from . import msgs as m
from .node import NodeCore, Outputs


class RosNode:
    """A NodeCore on a DDS domain with nav2_amcl's topics, QoS and services.

    Subscribes ``/tf_static``, ``/tf``, the map topic (when no map was given), ``/initialpose``
    and the scan topic; publishes ``/amcl_pose``, ``/tf`` (map -> odom), ``/particle_cloud``,
    ``/amcl/health`` (std_msgs/String, JSON, latched) and ``/diagnostics``
    (diagnostic_msgs/DiagnosticArray); serves ``reinitialize_global_localization``,
    ``request_nomotion_update`` (std_srvs/Empty) and ``set_initial_pose``
    (nav2_msgs/SetInitialPose), and the same actions as topics for RMWs whose service wire
    format differs (``/amcl/reinitialize_global_localization`` and
    ``/amcl/request_nomotion_update``, std_msgs/Empty; /initialpose is the topic of the third).
    """

    def __init__(self, core: NodeCore, domain_id: int, namespace: str = "/") -> None:
        from . import qos as Q
        from .transport import Participant

        self.core = core
        o = core.opt
        p = self.p = Participant(domain_id, namespace, on_error=self._take_error)
        self.pub_pose = p.writer("amcl_pose", m.PoseWithCovarianceStamped, Q.latched())
        self.pub_tf = p.writer("/tf", m.TFMessage, Q.reliable(100))
        self.pub_cloud = p.writer("particle_cloud", m.ParticleCloud, Q.sensor_data(10))
        self.pub_health = p.writer(f"{o.node_name}/health", m.String, Q.latched())
        self.pub_diag = p.writer("/diagnostics", m.DiagnosticArray, Q.reliable(10))
        p.subscribe("/tf_static", m.TFMessage, Q.latched(100),
                    lambda msg: core.on_tf(msg, True))
        p.subscribe("/tf", m.TFMessage, Q.reliable(100), lambda msg: core.on_tf(msg, False))
        if core.map is None:
            p.subscribe(o.map_topic, m.OccupancyGrid, Q.latched(3), core.on_map)
        p.subscribe("initialpose", m.PoseWithCovarianceStamped, Q.reliable(10),
                    core.on_initialpose)
        p.service("reinitialize_global_localization", m.EmptyRequestWire,
                  m.EmptyResponseWire, lambda req: core.reinitialize_global())
        p.service("request_nomotion_update", m.EmptyRequestWire, m.EmptyResponseWire,
                  lambda req: core.request_nomotion_update())
        p.service("set_initial_pose", m.SetInitialPoseRequestWire,
                  m.SetInitialPoseResponseWire, lambda req: core.on_initialpose(req.pose) and None)
        p.subscribe(f"{o.node_name}/reinitialize_global_localization", m.Empty, Q.reliable(10),
                    lambda msg: core.reinitialize_global())
        p.subscribe(f"{o.node_name}/request_nomotion_update", m.Empty, Q.reliable(10),
                    lambda msg: core.request_nomotion_update())
        # best effort as nav2 (depth 10 as nav2's SensorDataQoS): a late scan is not re-sent
        p.subscribe(o.scan_topic, m.LaserScan, Q.sensor_data(10), core.on_scan)
        p.announce_node(o.node_name, m.ParticipantEntitiesInfo, m.NodeEntitiesInfo, m.Gid)

    def _take_error(self, topic: str, e: Exception) -> None:
        self.core.warn(f"bad_sample:{topic}", f"a sample on {topic} could not be used "
                       f"({type(e).__name__}: {e})")

    def publish(self, out: Outputs) -> None:
        for msg in out.amcl_pose:
            self.pub_pose.write(msg)
        for msg in out.tf:
            self.pub_tf.write(msg)
        if out.particle_cloud and self.pub_cloud.get_publication_matched_status().current_count:
            self.pub_cloud.write(out.particle_cloud[-1]())
        for msg in out.health:
            self.pub_health.write(msg)
        for msg in out.diagnostics:
            self.pub_diag.write(msg)

    def spin(self, stop: Callable[[], bool]) -> None:
        """Run until ``stop()`` is true (checked at least every 50 ms)."""
        core = self.core
        while not stop():
            self.p.spin_once(0.005 if core.pending else 0.05)
            if stop():
                break
            try:
                self.publish(core.process())
            except Exception as e:  # never exit on our own: report and go on
                core.warn("internal_error", f"internal error {type(e).__name__}: {e}")

    def close(self) -> None:
        self.p.close()

"""A DDS participant that speaks ROS 2: topic and service name mapping, readers with callbacks,
a wait loop. The only module besides msgs/qos that touches Cyclone DDS.

Name mapping (ROS 2 design, "Topic and Service name mapping to DDS"; rmw_cyclonedds_cpp):
topic ``/scan`` (or ``scan`` in the root namespace) is the DDS topic ``rt/scan``; service
``/set_initial_pose`` is a request topic ``rq/set_initial_poseRequest`` and a reply topic
``rr/set_initial_poseReply``. A service's request reader and reply writer carry USER_DATA
``serviceid=<id>;`` (the same id on both), which rmw_cyclonedds clients look for to decide
that the service is available.
"""

from __future__ import annotations

import os
from collections.abc import Callable

from cyclonedds.core import (
    DDSException,
    InstanceState,
    ReadCondition,
    SampleState,
    ViewState,
    WaitSet,
)
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from ..errors import MclError
from . import qos as Q


class TransportError(MclError):
    """The DDS participant could not be made (bad domain id, bad CYCLONEDDS_URI...)."""


def ros_name(name: str, namespace: str = "/") -> str:
    """Fully qualified ROS name: ``scan`` -> ``/scan``, ``/a/b`` unchanged."""
    name = name.strip()
    if name.startswith("/"):
        return "/" + name.strip("/")
    ns = "/" + namespace.strip("/")
    return (ns.rstrip("/") + "/" + name.strip("/")) if ns != "/" else "/" + name.strip("/")


def dds_topic(name: str, prefix: str = "rt", suffix: str = "", namespace: str = "/") -> str:
    return f"{prefix}{ros_name(name, namespace)}{suffix}"


def domain_id_from_env(explicit: int | None) -> int:
    """``--domain-id`` when given, else ROS_DOMAIN_ID, else 0."""
    if explicit is not None:
        value = explicit
    else:
        text = os.environ.get("ROS_DOMAIN_ID", "").strip()
        try:
            value = int(text) if text else 0
        except ValueError:
            raise TransportError(f"ROS_DOMAIN_ID must be an integer, got '{text}'") from None
    if not 0 <= value <= 232:
        raise TransportError(f"domain id must be 0..232 (ROS 2), got {value}")
    return value


class Participant:
    """One DDS participant with ROS 2 naming; ``spin_once`` takes what arrived and calls the
    readers' callbacks in the order the readers were added."""

    def __init__(self, domain_id: int, namespace: str = "/",
                 on_error: Callable[[str, Exception], None] | None = None) -> None:
        try:
            self.dp = DomainParticipant(domain_id)
        except DDSException as e:
            raise TransportError(f"cannot join DDS domain {domain_id}: {e} (check "
                                 f"CYCLONEDDS_URI)") from None
        self.domain_id = domain_id
        self.namespace = namespace
        self.waitset = WaitSet(self.dp)
        self._readers: list[tuple[str, DataReader, ReadCondition, Callable, type]] = []
        self._topics: dict[str, Topic] = {}
        self.on_error = on_error or (lambda name, e: None)
        self._guid = str(self.dp.guid).replace("-", "")
        self.writers: list[DataWriter] = []  # every endpoint, for ros_discovery_info

    def _topic(self, dds_name: str, msgtype) -> Topic:
        t = self._topics.get(dds_name)
        if t is None:
            t = self._topics[dds_name] = Topic(self.dp, dds_name, msgtype)
        return t

    def writer(self, name: str, msgtype, qos) -> DataWriter:
        wr = DataWriter(self.dp, self._topic(dds_topic(name, namespace=self.namespace),
                                             msgtype), qos=qos)
        self.writers.append(wr)
        return wr

    def subscribe(self, name: str, msgtype, qos, callback: Callable) -> DataReader:
        return self._reader(dds_topic(name, namespace=self.namespace), msgtype, qos, callback)

    def _reader(self, dds_name: str, msgtype, qos, callback: Callable) -> DataReader:
        rd = DataReader(self.dp, self._topic(dds_name, msgtype), qos=qos)
        cond = ReadCondition(rd, SampleState.Any | ViewState.Any | InstanceState.Any)
        self.waitset.attach(cond)
        self._readers.append((dds_name, rd, cond, callback, msgtype))
        return rd

    def service(self, name: str, req_type, rep_type, handler: Callable) -> None:
        """A ROS 2 service as rmw_cyclonedds serves it. ``handler(request)`` returns the reply
        body as keyword fields (the request header is echoed)."""
        full = ros_name(name, self.namespace)
        sid = f"serviceid={self._guid}{len(self._readers):04x};"
        qos = Q.with_user_data(Q.reliable(10), sid)
        wr = DataWriter(self.dp, self._topic(f"rr{full}Reply", rep_type), qos=qos)
        self.writers.append(wr)

        def on_request(req) -> None:
            fields = handler(req) or {}
            wr.write(rep_type(client_id=req.client_id, sequence=req.sequence, **fields))

        self._reader(f"rq{full}Request", req_type, qos, on_request)

    def announce_node(self, node_name: str, msgtype_info, msgtype_node, msgtype_gid):
        """Publish rmw_dds_common's ``ros_discovery_info`` (what ``ros2 node list`` reads):
        this participant holds one node with all its readers and writers. The gids are the
        DDS GUIDs, 16 bytes (ROS 2 Iron and later; Humble used 24 and will not list it)."""
        def gid(entity) -> object:
            return msgtype_gid(data=list(entity.guid.bytes))

        node = msgtype_node(node_namespace=self.namespace, node_name=node_name,
                            reader_gid_seq=[gid(rd) for _n, rd, *_ in self._readers],
                            writer_gid_seq=[gid(w) for w in self.writers])
        wr = DataWriter(self.dp, self._topic("ros_discovery_info", msgtype_info),
                        qos=Q.latched(1))
        wr.write(msgtype_info(gid=gid(self.dp), node_entities_info_seq=[node]))
        self._discovery_writer = wr

    def spin_once(self, timeout_s: float) -> int:
        """Wait up to ``timeout_s`` for data, then take and dispatch all of it. Returns the
        number of samples dispatched."""
        try:
            self.waitset.wait(duration(seconds=max(0.0, timeout_s)))
        except DDSException:
            pass
        n = 0
        for name, rd, _cond, cb, msgtype in self._readers:
            for _ in range(1000):  # bounded: a flood cannot starve the other readers
                try:
                    samples = rd.take(N=64)
                except Exception as e:  # a sample that does not deserialize
                    self.on_error(name, e)
                    break
                if not samples:
                    break
                for s in samples:
                    if not isinstance(s, msgtype):
                        continue  # an invalid sample (dispose / unregister notification)
                    n += 1
                    try:
                        cb(s)
                    except Exception as e:  # a bug or an unforeseen input: report, go on
                        self.on_error(name, e)
        return n

    def close(self) -> None:
        for _name, _rd, cond, _cb, _t in self._readers:
            try:
                self.waitset.detach(cond)
            except Exception:
                pass
        self._readers.clear()

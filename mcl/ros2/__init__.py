"""ROS 2 on the wire without a ROS installation: ``mcl node`` and ``mcl play`` over DDS.

The DDS transport (the ``cyclonedds`` binding) is imported only by the modules of this package
that need it: ``msgs`` (message structs), ``qos``, ``transport`` (participant, readers,
writers, service endpoints) and the run loops in ``node`` and ``player``. ``tf`` (the
transform buffer), ``convert`` (message <-> core types) and the node's logic
(:class:`mcl.ros2.node.NodeCore`) can be tested without a network.
"""

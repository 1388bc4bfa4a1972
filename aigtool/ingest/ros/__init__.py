"""ROS messages <-> Records, for ROS 1 and ROS 2; the shared base of the ROS log readers.

Modules (``aigtool.ingest.ros.*``):

==========  =============================================================================
names       message type names; the spelling of types, topics and frame ids
classify    what a topic is (:func:`classify`), from the sensor registry :mod:`aigtool.sensors`
fast        hand-written decoders, and batch decoding of the fixed-layout types
generic     rosbags' message objects -> records (every non-standard type)
typestore   definitions, typestores, :class:`TypeResolver`
reader      connections, their decoders, :class:`RosLogReader` (the base of the ROS readers)
encode      records -> messages (for the writers, :mod:`aigtool.ingest.writers`)
wire        the byte-level pieces decoders and encoders share
==========  =============================================================================

Mapping (ROS 1 and ROS 2 names; the full rules are in docs/formats.md):

=====================================  ==========================================================
sensor_msgs/JointState                 JointState (positions only)
geometry_msgs/WrenchStamped            FootForce; leg from the topic (``topics.foot_wrench`` with
                                       ``{leg}``), else from frame_id ``{leg}_foot``
sensor_msgs/Range                      Range; ``laser`` on ``topics.laser``, ``ir`` on
                                       ``topics.ir``, elsewhere ``ir`` if radiation_type is
                                       INFRARED (1); ULTRASOUND elsewhere is not used
sensor_msgs/Imu                        Imu; orientation None when orientation_covariance[0] == -1
tf2_msgs/TFMessage, tf/tfMessage       Transform, one per entry; static on ``topics.tf_static``
nav_msgs/Odometry                      Odometry
sensor_msgs/LaserScan                  LaserScan
sensor_msgs/MultiEchoLaserScan         LaserScan of the first echo (NaN where a beam has none)
sensor_msgs/PointCloud2                PointCloud from the x, y, z fields (any numeric type,
                                       offset, endianness; points with a non-finite coordinate
                                       are dropped)
=====================================  ==========================================================

``t_ns`` is the header stamp when it is non-zero, else the log time. Frame ids lose a leading
``/`` (tf2 forbids it; old ROS 1 logs carry it).

Decoding: the high-rate types (JointState, WrenchStamped, Range, Imu), and TFMessage, Odometry,
LaserScan and MultiEchoLaserScan, have hand-written decoders for little-endian CDR (ROS 2) and
ROS 1 serialisation (``struct.unpack_from`` at fixed offsets), used when the log's definition
of the type is the standard one. PointCloud2, big-endian CDR and non-standard definitions go
through rosbags' generated deserialisers, with a typestore built from the definitions the log
carries, or rosbags' built-in types when it carries none (``TypeResolver``).

Encoding (for :mod:`aigtool.ingest.writers`): every mapped type is serialised by hand, byte for
byte what rosbags' serialisers write (tested), with one cached ``struct.Struct`` per frame id
for the high-rate types.
"""

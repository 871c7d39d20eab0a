"""rosbag2 bag I/O (MCAP storage, metadata version 9, ROS 2 Jazzy) without a ROS node.

- `BagWriter`: writes a bag directory from serialized CDR messages (zstd chunks, splitting
  by size/duration, periodic flush + fsync so a killed recorder loses at most one interval).
- `open_bag` / `BagReader`: topics, counts, time range, raw messages in log-time order.
- `series`: numpy series of Vector3Stamped, AccelStamped, JointState (controller state),
  decoded by the contract's CDR module; `messages.decode_message` for any other type.
- `recover`: rebuilds summary, footer and metadata.yaml of a bag whose recorder died, on the
  tolerant record scanner (`scanner`); `bulk` is the indexed read path of complete files.
- `qos`: the QoS profiles rosbag2 stores, and the contract's QoS table in that form.
- `bag_info`: what `fsm-bag info` prints (`cli`: the `fsm-bag` command).

Nothing here imports rclpy. See docs/bags.md for the exact bag contents.
"""

from fsm_bag.definitions import MessageType, lookup_type
from fsm_bag.errors import BagError, IncompleteBagError
from fsm_bag.info import BagInfo, TopicSummary, bag_info, format_info
from fsm_bag.messages import decode_message
from fsm_bag.metadata import BagMetadata, FileRecord, TopicRecord, read_metadata
from fsm_bag.reader import BagMessage, BagReader, FileInfo, TopicInfo, open_bag
from fsm_bag.recover import FileRecovery, RecoveryReport, recover
from fsm_bag.series import (
    AccelSeries,
    ControllerStateSeries,
    JointStateSeries,
    Vector3Series,
    controller_state,
    decode_accel_stamped,
    decode_joint_state,
    decode_vector3_stamped,
    read_accel,
    read_controller_state,
    read_joint_state,
    read_vector3,
    topic_for,
)
from fsm_bag.stored_qos import (
    INFINITE,
    Durability,
    History,
    Liveliness,
    QosDuration,
    QosProfile,
    Reliability,
    contract_qos,
    qos_from_rclpy,
)
from fsm_bag.writer import BagWriter, BagWriterOptions

__all__ = [
    'INFINITE',
    'AccelSeries',
    'BagError',
    'BagInfo',
    'BagMessage',
    'BagMetadata',
    'BagReader',
    'BagWriter',
    'BagWriterOptions',
    'ControllerStateSeries',
    'Durability',
    'FileInfo',
    'FileRecord',
    'FileRecovery',
    'History',
    'IncompleteBagError',
    'JointStateSeries',
    'Liveliness',
    'MessageType',
    'QosDuration',
    'QosProfile',
    'RecoveryReport',
    'Reliability',
    'TopicInfo',
    'TopicRecord',
    'TopicSummary',
    'Vector3Series',
    'bag_info',
    'contract_qos',
    'controller_state',
    'decode_accel_stamped',
    'decode_joint_state',
    'decode_message',
    'decode_vector3_stamped',
    'format_info',
    'lookup_type',
    'open_bag',
    'qos_from_rclpy',
    'read_accel',
    'read_controller_state',
    'read_joint_state',
    'read_metadata',
    'read_vector3',
    'recover',
    'topic_for',
]

"""rosbag2-compatible MCAP bags: writing, reading, wire-exact CDR, message schemas, repair.

schemas (message definitions, QoS YAML, BagError) and mcap_stream (MCAP records, chunks and
summary, written straight to the OS) <- writer (BagWriter); scan (one pass over a file, cut or
not) <- reader (read_bag, Bag, TopicData) and reindex (dvrk-reindex); cdr holds every CDR
layout, both directions.
"""

from dvrk_impedance.bags.cdr import FAST_TYPES
from dvrk_impedance.bags.reader import (
    Bag,
    RawMessage,
    TopicData,
    TopicInfo,
    iter_raw_messages,
    read_bag,
)
from dvrk_impedance.bags.schemas import (
    DEFAULT_QOS,
    BagError,
    message_definition,
    parse_qos_profiles,
    qos_profiles_yaml,
)
from dvrk_impedance.bags.writer import BagWriter

__all__ = [
    "BagError",
    "BagWriter",
    "Bag",
    "TopicData",
    "TopicInfo",
    "RawMessage",
    "DEFAULT_QOS",
    "FAST_TYPES",
    "message_definition",
    "qos_profiles_yaml",
    "parse_qos_profiles",
    "iter_raw_messages",
    "read_bag",
]

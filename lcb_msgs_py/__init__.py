"""lcb_msgs_py: the topic contract (names, message types, QoS, numpy <-> message codecs), in one place."""

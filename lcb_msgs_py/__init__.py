"""lcb_msgs_py: the topic contract of lcb_ros, in one place.

- `topics`: relative names, standard message types, who publishes and subscribes (no ROS import)
- `qos`: named QoS profiles (SENSOR, LATCHED, STATE, COMMAND, CLOCK) and the latent's deadline
- `codecs`: validated numpy <-> message for images, camera info, effector pose, action, clock
- `latent`: z_ACT as a labelled Float32MultiArray carrying stamp, instruction id, episode, seq
- `status`: task status, episode-start requests, /diagnostics helpers

Decoders raise `codecs.MalformedMessage` (a ValueError) with a `kind` for per-kind counting.
See docs/topics.md for the table.
"""

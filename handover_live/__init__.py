"""The release detector live in a robot cell, speaking ROS 2 on the wire without ROS.

`msgs` defines the ROS 2 messages the node needs as DDS types, `dds` opens the
participant, topics and QoS, `node` is the release logic of one handover (detector,
start, stale input, stamp gaps) without any transport, `serve` runs it on the FT topic
and `play` publishes recordings as an FT driver would.
"""

"""The release detector and the handover controller live in a robot cell, speaking ROS 2
on the wire without ROS.

`msgs` defines the ROS 2 messages the nodes need as DDS types, `dds` opens the
participant, topics and QoS, `node_frame` is what every live node runs in (the entry
with its zero on every way out, the endpoints, the loop, the event log). `node` is the
release logic of one handover (detector, start, stale input, stamp gaps) without any
transport, `serve` runs it on the FT topic (`config_serve`); `control` runs the
controller on a UR arm's topics (`config_control`, the driver's conventions in `ur`);
`sim_cell` is the simulated cell it runs against and `play` publishes recordings as an
FT driver would.
"""

"""The robot cell's description: UR10e and gripper parameters, and their kinematics.

Shared by the controller and the simulator (neither imports the other); the closed
loop that joins them lives in `handover_closed_loop`.
"""

"""The leg and joint order every layer shares: legs RF..LF, each coxa, femur, tibia.

A robot file's own order and names are mapped onto this one when it is read (hexwarp.robot.spec); every
array with a leg or joint axis, from the kernels to the exported controller, is in this order.
"""

LEGS: tuple[str, ...] = ("RF", "RM", "RB", "LB", "LM", "LF")
PARTS: tuple[str, ...] = ("coxa", "femur", "tibia")
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{part}" for leg in LEGS for part in PARTS)
NUM_LEGS = len(LEGS)
NUM_JOINTS = len(JOINT_NAMES)

"""The robot arm: kinematics, inverse kinematics for viewpoints, collision, feasibility, grasps,
placements of removed objects on the board, motion."""

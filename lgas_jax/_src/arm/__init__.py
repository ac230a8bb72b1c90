"""The robot arm: kinematics, inverse kinematics for viewpoints, collision, feasibility."""

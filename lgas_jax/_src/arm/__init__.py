"""The robot arm: model, kinematics, IK, collision, grasps and motion planning."""

"""The planner on a real robot (paper §V-B): a step-wise sensing session fed by RGB-D frames,
and recording and replay of simulated episodes.

frames: camera intrinsics and the checks of a frame; detections: the user's objects; session:
``SensingSession``; recording: ``record_episode``, ``save_recording`` / ``load_recording``,
``replay``; bag: ``read_bag``, a ROS 1 / ROS 2 bag's frames (rosbags). The sensor model of
the simulator is ``sensing.noise``.
"""

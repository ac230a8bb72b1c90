"""The planner on a real robot (issue 10, paper §V-B): a step-wise sensing session fed by RGB-D
frames, recording and replay of simulated episodes, and a sensor model for the simulator.

noise: ``SensorNoise`` and ``apply_sensor_noise`` (used by the jitted episode through
``SensingConfig.sensor_noise``); frames: camera intrinsics and the checks of a frame;
detections: the user's objects; session: ``SensingSession``; recording: ``record_episode``,
``save_recording`` / ``load_recording``, ``replay``.

Nothing is imported here: pipeline/config.py imports ``robot.noise``, and the session imports
the pipeline, so an eager import would be circular. Import the modules themselves.
"""

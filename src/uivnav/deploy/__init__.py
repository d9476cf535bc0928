"""Fly the Navigator on a vehicle: frame sources → failsafe loop → PWM law → ArduSub / ROS 2.

- :mod:`~uivnav.deploy.pwm`: the paper's PWM law, clamped;
- :mod:`~uivnav.deploy.vehicle`: the vehicle interface and a dry-run vehicle;
- :mod:`~uivnav.deploy.mavlink`: ArduSub over pymavlink (RC_CHANNELS_OVERRIDE);
- :mod:`~uivnav.deploy.sources`: simulator, OpenCV, folder, BlueOS (GStreamer) frame sources;
- :mod:`~uivnav.deploy.loop`: the ROS-free, hardware-free control loop with its failsafes;
- :mod:`~uivnav.deploy.recording`: the MCAP log;
- :mod:`~uivnav.deploy.ros2_node`: the ROS 2 node (optional ``ros2`` extra);
- :mod:`~uivnav.deploy.sim_vehicle`: a simulated BlueROV2 that speaks ArduSub MAVLink (the only
  deploy module that imports :mod:`uivnav.sim`, for end-to-end tests).
"""

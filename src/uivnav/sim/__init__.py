"""The simulator: site maps and scenarios, vehicle kinematics, the camera renderer with
underwater optics, metrics, the Gymnasium env, and the closed-loop rollout every method flies."""

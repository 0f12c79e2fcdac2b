"""Control (SPEC §4–§6): trajectories, the super-twisting and smooth sliding-mode laws, the wind
observer, the ArduPilot-style PID and adaptive-STA baselines, setpoint limits, and the
octorotor's allocation and fault-tolerant strategies. No module here reads the clock or MAVLink."""

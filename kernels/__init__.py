"""Warp kernels of the simulation: joint PD and AK80-6 actuator model, course layout, batched LiDAR."""

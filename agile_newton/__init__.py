"""Agile quadruped locomotion with a mentor (Iscen et al.): a simulated Unitree A1 on Newton and Warp."""

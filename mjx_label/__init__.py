"""mjx_label: objects, antipodal grasp candidates and simulated grasp labels (MJX and MuJoCo C).

Lands with issue 3; it builds its scenes from `procgrip.Gripper` folders.
"""

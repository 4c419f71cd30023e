"""A robot from a URDF with your own stiffness and motor inertia, a spline path through
joint waypoints, bounds per joint, and the trajectory at 1 kHz for a controller."""

import numpy as np

import flextopp as ft

# a URDF of the example-robot-data package; ft.Robot.from_urdf(path, ...) reads any other
robot = ft.Robot.from_example_robot_data("asr_twodof_description/urdf/TwoDofs.urdf",
                                         stiffness=[3.7, 2.1], motor_inertia=[0.023, 0.023],
                                         gravity=[0.0, -9.81, 0.0])
u = np.linspace(0.0, 1.0, 9)
path = ft.SplinePath(np.column_stack([-0.8 + 1.6 * u, 0.6 * np.sin(np.pi * u) - 0.3]))
bounds = ft.Bounds(
    link_velocity=ft.Bound.symmetric([6.0, 6.0]),
    link_acceleration=ft.Bound.symmetric([50.0, 50.0]),
    motor_angle=ft.Bound.symmetric([1.75, 1.75]),
    motor_velocity=ft.Bound.symmetric([3.0, 2.5]),
    motor_torque=ft.Bound.symmetric([3.0, 2.0]),
    elastic_deflection=ft.Bound.symmetric([0.5, 0.5]),
)
plan = ft.plan(robot, path, bounds, "ed")
print(plan.summary())
traj = plan.sample(1000.0)               # t, s, and every signal per joint
print("samples:", traj.t.size, "motor angle reference at t = 0.1 s:",
      traj.signals["motor_angle"][100], "feed-forward torque:", traj.signals["motor_torque"][100])

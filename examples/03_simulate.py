"""Execute R and ED plans on the simulated elastic robot (the paper's Table II)."""

import flextopp as ft

case = ft.load_case("qb-2dof")
for method in ("r", "ed"):
    plan = ft.plan(case.robot, case.path, case.bounds, method)
    res = ft.simulate(plan, ft.SimulationOptions(viscous_friction=0.005))
    print(f"{method.upper()}: executed T = {res.duration:.3f} s, motor velocity peak "
          f"{res.peaks['motor_velocity']:.2f}, motor torque peak {res.peaks['motor_torque']:.2f}"
          f" (x bound), link tracking error {res.tracking_error:.2e} rad")

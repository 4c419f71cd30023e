"""Plan the paper's case with the three methods and print the Table I analog."""

import flextopp as ft

case = ft.load_case("qb-2dof")
for method in ("r", "ic", "ed"):
    plan = ft.plan(case.robot, case.path, case.bounds, method)
    v = plan.verification
    print(f"{method.upper():>2}: T = {plan.duration:.4f} s, status {plan.status.value}, "
          f"motor velocity peak {v.peak('motor_velocity'):.3f}, "
          f"motor torque peak {v.peak('motor_torque'):.3f} (x bound)")

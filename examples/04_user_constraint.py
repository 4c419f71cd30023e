"""A bound no built-in quantity covers, given as a user constraint: the kinetic energy of the
Panda's links, E = q_dot^T M(q) q_dot / 2, at most 1 J (a collaborative robot's energy
limit, as in power-and-force-limited operation).  It is toppra's second-order form
A(q) q_ddot + q_dot^T B(q) q_dot + f(q) with A = 0, B = M / 2, f = 0; flextopp plans it
with the elastic joints (ED), checks it densely, and reports it like any other bound."""

import numpy as np
import pinocchio as pin

import flextopp as ft

case = ft.load_case("panda-sea")
model = case.robot.model
data = model.createData()


def half_mass_matrix(q):
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T          # crba fills the upper triangle
    return 0.5 * M[None, :, :]                 # one component: (1, n, n)


energy = ft.Constraint.second_order(
    "kinetic_energy", A=lambda q: np.zeros((1, model.nv)), B=half_mass_matrix,
    lower=[-1.0], upper=[1.0], unit="J")



def energy_peak(plan):
    """The largest kinetic energy along the sampled motion, by Pinocchio itself."""
    tr = plan.sample(1000.0)
    qd = tr.signals["link_velocity"]
    return max(pin.computeKineticEnergy(model, data, q, v) for q, v in zip(tr.q, qd))


free = ft.plan(case.robot, case.path, case.bounds, "ed")
limited = ft.plan(case.robot, case.path, case.bounds, "ed", constraints=[energy])
print(f"without the limit: T = {free.duration:.4f} s, peak kinetic energy "
      f"{energy_peak(free):.3f} J")
print(f"with E <= 1 J:     T = {limited.duration:.4f} s, peak kinetic energy "
      f"{energy_peak(limited):.4f} J (status {limited.status.value}; dense check "
      f"{limited.verification.peak('kinetic_energy'):.4f} of the bound)")

"""Every numerical tolerance of the test suite, with its reason."""

#: projected dynamics vs a closed form / AD reference.  The s-derivatives are 7-point
#: central differences in the Taylor variable (truncation ~1e-13, round-off ~1e-11 relative
#: for the second derivative at the chosen step); 1e-8 leaves two orders of margin.
PROJECTED_REL = 1e-8

#: signals vs the time-domain computation.  Position/velocity-level signals use only the
#: projected dynamics (as above) and Pinocchio's analytic RNEA derivatives.
SIGNAL_REL = 1e-8
#: motor acceleration and torque need d^2 tau_e / dt^2 in the reference, taken as a
#: Richardson-extrapolated central difference of the analytic d tau_e / dt (error ~1e-10).
SIGNAL_REL_SECOND = 1e-7

#: path derivative checks by a central difference with step h = 1e-4: error h^2/6 times the
#: derivative two orders up, which is up to ~1e3 times the checked one for the random-walk
#: spline (measured 4e-6); a wrong formula is off by O(1).
PATH_FD_REL = 1e-4

#: T at N = 150 vs an independent continuous-time optimum.  The discretisation error of T at
#: N = 150 is <= 3e-4 (grid refinement, docs/bench/planners.md); the references' own errors
#: are of the same order (OCP at 200 steps: 2-3e-4 above its limit; LP at 400 steps: 1e-5;
#: toppra at 2000 intervals: ~1e-4); measured agreement <= 2e-4.  5e-4 catches a 0.05 %
#: regression (the contract is 0.3 %).
T_REL = 5e-4

#: the dense contract of every optimal plan at the default PlanOptions.dense_tolerance
#: (1 + 0.1 %): the refinement adds constraint points until the dense peaks meet it.
PEAK = 1.001

#: true duration vs an adaptive quadrature of int du / sqrt(b): both integrate a smooth
#: positive function; scipy's quad reaches ~1e-12, the 16-point Gauss rule better.
DURATION_REL = 1e-9

#: peaks recomputed in the time domain from the sampled s(t) (Pinocchio RNEA, analytic
#: derivatives, central differences in time at 20 kHz) vs the plan's own check on 10 points
#: per grid interval: the two sample different points and the differences cross jumps of
#: the fifth derivative of s at the grid nodes; measured <= 7.6e-4 (panda-sea motor torque)
PEAK_TIME_DOMAIN = 2e-3

#: T with a bound that steps in s: the C^3 b(u) rounds the corners of the velocity profile
#: over about one grid interval at each step (measured 5.9e-4 at N = 150, two steps)
T_REL_STEP_BOUND = 1.5e-3

#: T of two local solves of the same discretised problem (a plan's continuation and a
#: re-plan of its remainder, the principle of optimality): each is a KKT point to tol 1e-9
#: (the tests assert that neither ended "solved to acceptable level", 1e-7), whose barrier
#: leaves a bias in T of ~1e-7 (docs/method.md, the banded solver); measured
#: 4.5e-10 and 1e-9.  1e-6 leaves margin; a re-plan that stops early or at another point of
#: the remainder is off by >= 1e-5.
T_REL_SAME_PROBLEM = 1e-6

#: T of method R on a curved path vs toppra on the same path (its own derivatives),
#: Richardson-extrapolated from 8000 and 16000 intervals (toppra converges at first order:
#: its T moved 6.9e-4 and 3.6e-4 s between 4000, 8000, 16000; the extrapolation leaves
#: ~1e-5); flextopp at N = 1200 is ~2e-5 from its own limit (second order).  Measured
#: 2.0e-5 relative; 1e-4 catches a flextopp T that undercuts the optimum by the 0.1-0.25 %
#: a loose dense check allowed.
T_REL_TOPPRA_CURVED = 1e-4

#: energy drift of the simulator's RK4 at h = 1e-4 s on oscillations of at most ~50 rad/s:
#: (w h)^4 per step (measured 5e-11 relative on the vertical arm with antagonistic pairs)
ENERGY_REL = 1e-8

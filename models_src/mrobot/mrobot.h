/* MRobot arm: the hand-written half of the mechanics (the generated half is mrobot_dynamics.h).
 * Shared by the MRobotArm FMU (forward dynamics, integration) and the MRobotSupervisor FMU
 * (inverse kinematics, inverse dynamics of the reference with the nominal parameters). */
#ifndef MROBOT_H
#define MROBOT_H

#include "mrobot_dynamics.h"

/* NULL if the parameters describe a physical arm; otherwise why not, with *bad set to the index
 * of the offending parameter in the group (its value reference is VR_L1 + *bad). */
const char *mrobot_check_params(const MRobotParams *p, int *bad);

/* The terms of mrobot_dynamics_terms one at a time (for tests and analysis; the integrator and
 * the inverse dynamics take all three at once). */
void mrobot_mass_matrix(const MRobotParams *p, const double q[3], double M[9]);
void mrobot_coriolis(const MRobotParams *p, const double q[3], const double dq[3], double c[3]);
void mrobot_gravity(const MRobotParams *p, const double q[3], double G[3]);

/* ddq = M^-1 (tau - C dq - G - b dq). Returns 0 if M(q) is not positive definite. */
int mrobot_forward_dynamics(const MRobotParams *p, const double q[3], const double dq[3], const double tau[3],
                            double ddq[3]);

/* tau = M ddq + C dq + G + b dq: the joint torques that produce ddq. */
void mrobot_inverse_dynamics(const MRobotParams *p, const double q[3], const double dq[3], const double ddq[3],
                             double tau[3]);

/* One classical Runge-Kutta step of length h with tau held. Returns 0 on a non-finite result. */
int mrobot_rk4_step(const MRobotParams *p, double q[3], double dq[3], const double tau[3], double h);

/* Solve the symmetric positive definite 3x3 system A x = b (row-major) by Cholesky.
 * Returns 0 if A is not positive definite. */
int mrobot_solve_spd3(const double A[9], const double b[3], double x[3]);

#endif

/* Numerical inverse kinematics of the end point: Newton steps with the Jacobian, damped least
 * squares near singular poses (the seed's q <- q + pinv(J) (p_ref - FK(q)), made robust). */
#ifndef IK_H
#define IK_H

#include "mrobot.h"

/* Status bits of a reference (the `status` output). */
enum { IK_OUTSIDE = 1, IK_NOT_CONVERGED = 2, IK_NEAR_SINGULAR = 4 };
#define IK_FAILED (IK_OUTSIDE | IK_NOT_CONVERGED)

typedef struct {
    double tol;             /* stop when |p_ref - FK(q)| < tol [m] */
    int max_iter;           /* iteration cap */
    double damping;         /* largest damping lambda, at a singular pose [m/rad] */
    double sigma_threshold; /* damping starts below this smallest singular value [m/rad] */
} IkSettings;

typedef struct {
    double residual;  /* |p_ref - FK(q)| at the returned q [m] */
    int iterations;   /* Newton steps taken */
    double sigma_min; /* smallest singular value of J at the returned q [m/rad] */
    int status;       /* IK_* bits */
} IkResult;

/* Smallest singular value of the end-point Jacobian at q [m/rad]. */
double ik_sigma_min(const MRobotParams *p, const double q[3]);

/* lambda^2 of damped least squares for the smallest singular value sigma: zero above the threshold,
 * rising smoothly to damping^2 at sigma = 0. */
double ik_lambda2(const IkSettings *s, double sigma);

/* x = J^T (J J^T + lambda2 I)^-1 b: J^-1 b when lambda2 = 0 and J is regular. Returns 0 if the
 * system is singular (lambda2 = 0 at a singular J). */
int ik_dls_solve(const double J[9], double lambda2, const double b[3], double x[3]);

/* IK_OUTSIDE if the target lies outside the shell |L2 - L3| <= |p - shoulder| <= L2 + L3 around the
 * shoulder (joint 2 at (0, 0, L1)), where no pose reaches it; else 0. */
int ik_workspace_check(const MRobotParams *p, const double target[3]);

/* Solve FK(q) = target starting from q (the warm start), in place; the result says how well. */
void ik_solve(const MRobotParams *p, const IkSettings *s, const double target[3], double q[3], IkResult *r);

#endif

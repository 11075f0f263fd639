/* Newton / damped-least-squares inverse kinematics of the MRobot end point. */
#include <math.h>

#include "ik.h"

#define TWO_PI_3 2.0943951023931957 /* 2 pi / 3: the third root of the characteristic cubic */

/* Smallest eigenvalue of a symmetric positive semi-definite 3x3 matrix (closed form, trigonometric). */
static double sym3_min_eigenvalue(const double A[9]) {
    const double off = A[1] * A[1] + A[2] * A[2] + A[5] * A[5];
    const double q = (A[0] + A[4] + A[8]) / 3.0;
    const double d0 = A[0] - q, d1 = A[4] - q, d2 = A[8] - q;
    const double p = sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * off) / 6.0);
    double det_b, r;
    if (p <= 1e-300) return q; /* A = q I */
    /* det((A - q I) / p) / 2 = cos(3 phi) */
    det_b = (d0 * (d1 * d2 - A[5] * A[5]) - A[1] * (A[1] * d2 - A[5] * A[2]) + A[2] * (A[1] * A[5] - d1 * A[2])) /
            (p * p * p);
    r = det_b / 2.0;
    r = r < -1.0 ? -1.0 : (r > 1.0 ? 1.0 : r);
    return q + 2.0 * p * cos(acos(r) / 3.0 + TWO_PI_3);
}

/* J J^T (+ lambda2 I), symmetric, row-major */
static void jjt(const double J[9], double lambda2, double A[9]) {
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            A[3 * i + j] = J[3 * i] * J[3 * j] + J[3 * i + 1] * J[3 * j + 1] + J[3 * i + 2] * J[3 * j + 2] +
                           (i == j ? lambda2 : 0.0);
}

/* The base joint turns the whole arm about the vertical: J(q1, q2, q3) = Rz(q1) J(0, q2, q3), whose
 * singular values are those of J(0, q2, q3). Taken there, they do not move with q1 even by rounding
 * (J J^T's closed-form eigenvalue at q1 moved by up to 7e-14 relative), as the model description
 * declares: sigma_min at initialization depends on q_home[2] and q_home[3], not q_home[1]. */
double ik_sigma_min(const MRobotParams *p, const double q[3]) {
    const double base_frame[3] = {0.0, q[1], q[2]};
    double J[9], A[9], lam;
    mrobot_jacobian(p, base_frame, J);
    jjt(J, 0.0, A);
    lam = sym3_min_eigenvalue(A);
    return lam > 0.0 ? sqrt(lam) : 0.0;
}

double ik_lambda2(const IkSettings *s, double sigma) {
    double x;
    if (sigma >= s->sigma_threshold) return 0.0;
    x = sigma / s->sigma_threshold;
    return s->damping * s->damping * (1.0 - x * x);
}

int ik_dls_solve(const double J[9], double lambda2, const double b[3], double x[3]) {
    double A[9], y[3];
    jjt(J, lambda2, A);
    if (!mrobot_solve_spd3(A, b, y)) return 0;
    for (int j = 0; j < 3; j++) x[j] = J[j] * y[0] + J[3 + j] * y[1] + J[6 + j] * y[2];
    return 1;
}

int ik_workspace_check(const MRobotParams *p, const double target[3]) {
    const double dz = target[2] - p->L1;
    const double r = sqrt(target[0] * target[0] + target[1] * target[1] + dz * dz);
    return (r > p->L2 + p->L3 || r < fabs(p->L2 - p->L3)) ? IK_OUTSIDE : 0;
}

/* |target - FK(q)|, with the error vector in e */
static double position_error(const MRobotParams *p, const double target[3], const double q[3], double e[3]) {
    double E[3];
    mrobot_fk(p, q, E);
    for (int i = 0; i < 3; i++) e[i] = target[i] - E[i];
    return sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
}

/* One damped Newton step with backtracking: the step is halved until the error decreases, so every
 * accepted step brings FK(q) closer to the target (for a target out of reach: towards the closest
 * reachable point instead of jumping about). Returns 0 if no step helps (a local minimum). */
static int newton_step(const MRobotParams *p, const IkSettings *s, const double target[3], double q[3], double e[3],
                       double *err) {
    double J[9], dq[3], q_try[3], e_try[3], step = 1.0;
    mrobot_jacobian(p, q, J);
    /* damping > 0 below the threshold keeps the system regular even at a singular pose */
    if (!ik_dls_solve(J, ik_lambda2(s, ik_sigma_min(p, q)), e, dq)) return 0;
    for (int halving = 0; halving < 10; halving++, step *= 0.5) {
        double err_try;
        for (int j = 0; j < 3; j++) q_try[j] = q[j] + step * dq[j];
        err_try = position_error(p, target, q_try, e_try);
        if (err_try < *err) {
            for (int j = 0; j < 3; j++) {
                q[j] = q_try[j];
                e[j] = e_try[j];
            }
            *err = err_try;
            return 1;
        }
    }
    return 0;
}

void ik_solve(const MRobotParams *p, const IkSettings *s, const double target[3], double q[3], IkResult *r) {
    double e[3];
    double err = position_error(p, target, q, e);
    int it = 0;
    while (!(err < s->tol) && it < s->max_iter && newton_step(p, s, target, q, e, &err)) it++;
    r->residual = err;
    r->iterations = it;
    r->sigma_min = ik_sigma_min(p, q);
    r->status = ik_workspace_check(p, target) | (err < s->tol ? 0 : IK_NOT_CONVERGED) |
                (r->sigma_min < s->sigma_threshold ? IK_NEAR_SINGULAR : 0);
}

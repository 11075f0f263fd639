/* MRobotSupervisor: the planned motion, its IK and the feedforward, behind the shared FMI layer.
 *
 * Motion (phase output): 0 approach, a joint-space quintic from q_home to the IK solution at the
 * first waypoint (q_ref from interpolation, no IK: the arm may move freely between two poses);
 * 1 drawing, the Cartesian path (dwell, waypoints, dwell) with IK at every communication point;
 * 2 return, a joint-space quintic back to q_home; 3 done, holding q_home.
 *
 * Every output at a communication point is the reference at that time: model_step computes the
 * values for t + h, model_initialize those for the start time. The plan is a function of time only
 * (the IK warm start changes the solution by less than ik_tol), so the outputs do not depend on the
 * communication step size.
 *
 * Workspace policy: a target outside the workspace, or an IK that does not converge below ik_tol
 * within ik_max_iter, is logged with its time and position and sets the status output. With
 * stop_on_ik_failure (default) it is FMU_ERROR: the run stops instead of producing a wrong motion.
 * Otherwise the step returns FMU_WARNING and the reference is the damped least-squares best
 * solution (the reachable pose closest to the target). The whole path is checked at
 * initialization, so a bad path is refused before the first step. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmu_instance.h"
#include "waypoints.h"

/* IK continuation: the warm start is carried along the path in steps of at most this path time
 * (whatever the communication step), and to the first waypoint in steps of at most this length,
 * so Newton always starts within a few mm of the solution and keeps the branch followed so far. */
#define TRACK_DT    5e-3 /* s */
#define APPROACH_DS 2e-3 /* m */

typedef struct {
    double q[3], dq[3], ddq[3]; /* joint reference [rad, rad/s, rad/s2] */
    double p[3], v[3], a[3];    /* end-point reference [m, m/s, m/s2] */
} Reference;

static double norm3(const double x[3]) { return sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]); }

static double clamp(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* ------------------------------------------------------------------------------------- parameters */

/* Orthonormal letter axes from letter_u, letter_v (v's part along u removed). */
static FmuStatus letter_axes(ModelInstance *m, double u[3], double v[3]) {
    const double *ru = &m->data.r[VR_letter_u], *rv = &m->data.r[VR_letter_v];
    const double nu = norm3(ru);
    double uv, nv;
    if (!(nu > 1e-9)) return fmu_require(m, 0, VR_letter_u, "the letter's width direction must not be zero");
    for (int i = 0; i < 3; i++) u[i] = ru[i] / nu;
    uv = rv[0] * u[0] + rv[1] * u[1] + rv[2] * u[2];
    for (int i = 0; i < 3; i++) v[i] = rv[i] - uv * u[i];
    nv = norm3(v);
    if (!(nv > 1e-6 * norm3(rv)) || !(nv > 1e-9))
        return fmu_require(m, 0, VR_letter_v, "the letter's height direction must not be zero or parallel to letter_u");
    for (int i = 0; i < 3; i++) v[i] /= nv;
    return FMU_OK;
}

FmuStatus model_apply_parameters(ModelInstance *m) {
    ModelData *d = &m->data.model;
    MRobotParams p;
    double u[3], v[3];
    int bad;
    const char *why;
    mrobot_params_from_array(&p, &m->data.r[VR_L1]);
    why = mrobot_check_params(&p, &bad);
    if (why) return fmu_require(m, 0, (unsigned)(VR_L1 + bad), why);
    if (letter_axes(m, u, v) != FMU_OK) return FMU_ERROR;
    d->arm = p;
    memcpy(d->u, u, sizeof u);
    memcpy(d->v, v, sizeof v);
    d->ik.tol = m->data.r[VR_ik_tol];
    d->ik.max_iter = m->data.i[VR_ik_max_iter];
    d->ik.damping = m->data.r[VR_ik_damping];
    d->ik.sigma_threshold = m->data.r[VR_ik_sigma_min];
    return FMU_OK;
}

/* ---------------------------------------------------------------------------------------- logging */

static void describe_target(const ModelInstance *m, double t, const double p[3], const IkResult *r, char *out,
                            size_t size) {
    const MRobotParams *a = &m->data.model.arm;
    const double rho = sqrt(p[0] * p[0] + p[1] * p[1] + (p[2] - a->L1) * (p[2] - a->L1));
    snprintf(out, size,
             "t = %.6f s: IK target p_ref = (%.6f, %.6f, %.6f) m %s (|p - shoulder| = %.6f m, "
             "reach %.3f .. %.3f m); residual %.3g m after %d iterations (ik_tol %.3g m), sigma_min(J) = %.3g m/rad",
             t, p[0], p[1], p[2], (r->status & IK_OUTSIDE) ? "is outside the workspace" : "is not reached", rho,
             fabs(a->L2 - a->L3), a->L2 + a->L3, r->residual, r->iterations, m->data.model.ik.tol, r->sigma_min);
}

/* Log a change of the status bits. FMU_ERROR for a failure with stop_on_ik_failure; FMU_WARNING
 * while a failure (without it) or a near-singular pose lasts. */
/* The log follows the worst class of the status (failure, near-singular, regular), so a status
 * flickering between two failure codes is logged once. */
static int status_class(int status) { return (status & IK_FAILED) ? 2 : (status ? 1 : 0); }

static FmuStatus report(ModelInstance *m, double t, const double p[3], const IkResult *r) {
    ModelData *d = &m->data.model;
    const int changed = status_class(r->status) != status_class(d->reported);
    char text[640];
    if (r->status & IK_FAILED) {
        describe_target(m, t, p, r, text, sizeof text);
        if (m->data.b[VR_stop_on_ik_failure]) {
            fmu_error(m, "%s; stop_on_ik_failure is true: stopping", text);
            return FMU_ERROR;
        }
        if (changed) fmu_warning(m, "%s; continuing with the closest reachable pose (status %d)", text, r->status);
    } else if ((r->status & IK_NEAR_SINGULAR) && changed) {
        fmu_warning(m,
                    "t = %.6f s: near a singular pose, sigma_min(J) = %.3g m/rad < ik_sigma_min = %.3g m/rad: "
                    "damped least squares, dq_ref and ddq_ref are approximate (status %d)",
                    t, r->sigma_min, d->ik.sigma_threshold, r->status);
    } else if (changed) {
        fmu_event(m, "t = %.6f s: the reference is regular again (status 0)", t);
    }
    d->reported = r->status;
    return r->status ? FMU_WARNING : FMU_OK;
}

/* -------------------------------------------------------------------------------------------- IK */

/* Carry the IK solution (t_ik, q_ik) along the path to time t in steps of at most TRACK_DT; the
 * end-point reference at t and the result of its solve come back. */
static void track(ModelData *d, const ModelPlan *plan, double t, Reference *ref, IkResult *r) {
    const double from = clamp(d->t_ik, plan->tl.t_path, plan->tl.t_path_end);
    const double to = clamp(t, plan->tl.t_path, plan->tl.t_path_end);
    const double n_sub = ceil(fabs(to - from) / TRACK_DT - 1e-9);
    const int n = n_sub < 1.0 ? 1 : (int)n_sub;
    for (int k = 1; k <= n; k++) {
        const double tk = k == n ? to : from + (to - from) * (double)k / (double)n;
        path_eval(&plan->path, tk - plan->tl.t_path, ref->p, ref->v, ref->a);
        ik_solve(&d->arm, &d->ik, ref->p, d->q_ik, r);
    }
    d->t_ik = t;
}

/* q_start: IK at the first waypoint, continued from the home pose along the straight line from
 * FK(q_home) (the intermediate points are only seeds). */
static void solve_start(ModelData *d, const Path *path, const double q_home[3], IkResult *r) {
    double from[3], target[3];
    double n_sub;
    int n;
    mrobot_fk(&d->arm, q_home, from);
    for (int i = 0; i < 3; i++) target[i] = path->p[0][i] - from[i];
    n_sub = ceil(norm3(target) / APPROACH_DS);
    n = n_sub < 1.0 ? 1 : (int)n_sub;
    memcpy(d->q_ik, q_home, sizeof d->q_ik);
    for (int k = 1; k <= n; k++) {
        for (int i = 0; i < 3; i++) target[i] = from[i] + (path->p[0][i] - from[i]) * (double)k / (double)n;
        ik_solve(&d->arm, &d->ik, target, d->q_ik, r);
    }
}

/* --------------------------------------------------------------------------------------- the plan */

static FmuStatus build_path(ModelInstance *m, Path *path) {
    ModelData *d = &m->data.model;
    const char *file = m->s[VR_path_file];
    char msg[768];
    if (!file || !*file) {
        path_letter_m(path, &m->data.r[VR_letter_centre], d->u, d->v, m->data.r[VR_letter_width],
                      m->data.r[VR_letter_height], m->data.r[VR_draw_speed]);
        return FMU_OK;
    }
    if (!waypoints_read_csv(file, path, msg, sizeof msg)) {
        fmu_error(m, "%s", msg);
        return FMU_ERROR;
    }
    fmu_event(m, "path_file '%s': %d waypoints over %g s", file, path->n, path->t[path->n - 1]);
    return FMU_OK;
}

/* Join the waypoints as path_shape asks. The smooth path's fit goes to the log: a stretching of
 * its times shows nowhere else but in the timing. */
static FmuStatus shape_path(ModelInstance *m, Path *path) {
    const Spline *s = &path->smooth;
    if (!path_set_shape(path, m->data.i[VR_path_shape], m->data.r[VR_v_max], m->data.r[VR_a_max])) {
        fmu_error(m,
                  "path_shape 1: the spline through the waypoints, kept within v_max = %g m/s and a_max = %g "
                  "m/s2, has no finite times or positions (peak speed %g m/s, peak acceleration %g m/s2): are the "
                  "waypoints' positions in metres?",
                  m->data.r[VR_v_max], m->data.r[VR_a_max], s->peak_speed, s->peak_acceleration);
        return FMU_ERROR;
    }
    if (path->shape != PATH_SMOOTH) return FMU_OK;
    fmu_event(m,
              "path_shape 1: C2 spline through %d waypoints over %.9g s (waypoint times x %.9g); peak speed "
              "%.6g m/s (v_max %g m/s), peak acceleration %.6g m/s2 (a_max %g m/s2)",
              path->n, path_duration(path), s->time_scale, s->peak_speed, m->data.r[VR_v_max], s->peak_acceleration,
              m->data.r[VR_a_max]);
    return FMU_OK;
}

/* Check the whole path at initialization: IK from the home pose to the first waypoint, then along
 * the path in TRACK_DT steps, reporting the first failing target. Leaves q_start, q_end and the
 * warm start at the first waypoint. */
static FmuStatus check_plan(ModelInstance *m) {
    ModelData *d = &m->data.model;
    ModelPlan *plan = &m->data.plan;
    Reference ref;
    IkResult r;
    FmuStatus status;
    int failed;
    solve_start(d, &plan->path, &m->data.r[VR_q_home], &r);
    status = report(m, plan->tl.t_draw, plan->path.p[0], &r);
    failed = r.status & IK_FAILED;
    memcpy(plan->q_start, d->q_ik, sizeof plan->q_start);
    d->t_ik = plan->tl.t_path;
    for (double t = plan->tl.t_path; status != FMU_ERROR && t < plan->tl.t_path_end + TRACK_DT; t += TRACK_DT) {
        track(d, plan, t, &ref, &r);
        if ((r.status & IK_FAILED) && !failed) status = report(m, t, ref.p, &r); /* the first failure */
        failed |= r.status & IK_FAILED;
    }
    memcpy(plan->q_end, d->q_ik, sizeof plan->q_end);
    memcpy(d->q_ik, plan->q_start, sizeof d->q_ik);
    d->t_ik = plan->tl.t_path;
    d->reported = 0;
    return status;
}

/* ------------------------------------------------------------------------------------ the reference */

/* End-point reference of a joint-space reference (approach, return, hold). */
static void joint_space(const ModelData *d, Reference *ref, IkResult *r) {
    double J[9], jd[3];
    mrobot_fk(&d->arm, ref->q, ref->p);
    mrobot_jacobian(&d->arm, ref->q, J);
    mrobot_jdot_dq(&d->arm, ref->q, ref->dq, jd);
    for (int i = 0; i < 3; i++) {
        ref->v[i] = J[3 * i] * ref->dq[0] + J[3 * i + 1] * ref->dq[1] + J[3 * i + 2] * ref->dq[2];
        ref->a[i] = J[3 * i] * ref->ddq[0] + J[3 * i + 1] * ref->ddq[1] + J[3 * i + 2] * ref->ddq[2] + jd[i];
    }
    r->residual = 0.0;
    r->iterations = 0;
    r->sigma_min = ik_sigma_min(&d->arm, ref->q);
    r->status = 0;
}

/* Joint reference of the Cartesian path: IK, then dq = J^-1 v and ddq = J^-1 (a - Jdot dq). */
static void cartesian(ModelData *d, const ModelPlan *plan, double t, Reference *ref, IkResult *r) {
    double J[9], jd[3], rhs[3], lambda2;
    track(d, plan, t, ref, r);
    memcpy(ref->q, d->q_ik, sizeof ref->q);
    mrobot_jacobian(&d->arm, ref->q, J);
    lambda2 = ik_lambda2(&d->ik, r->sigma_min); /* 0 away from singular poses: the exact inverse */
    if (!ik_dls_solve(J, lambda2, ref->v, ref->dq)) {
        memset(ref->dq, 0, sizeof ref->dq);
        r->status |= IK_NOT_CONVERGED;
    }
    mrobot_jdot_dq(&d->arm, ref->q, ref->dq, jd);
    for (int i = 0; i < 3; i++) rhs[i] = ref->a[i] - jd[i];
    if (!ik_dls_solve(J, lambda2, rhs, ref->ddq)) {
        memset(ref->ddq, 0, sizeof ref->ddq);
        r->status |= IK_NOT_CONVERGED;
    }
}

static void write_outputs(ModelInstance *m, int phase, const Reference *ref, const IkResult *r) {
    double *out = m->data.r;
    for (int i = 0; i < 3; i++) {
        out[VR_q_ref + i] = ref->q[i];
        out[VR_dq_ref + i] = ref->dq[i];
        out[VR_ddq_ref + i] = ref->ddq[i];
        out[VR_p_ref + i] = ref->p[i];
        out[VR_v_ref + i] = ref->v[i];
        out[VR_a_ref + i] = ref->a[i];
    }
    mrobot_inverse_dynamics(&m->data.model.arm, ref->q, ref->dq, ref->ddq, &out[VR_tau_ff]);
    out[VR_ik_residual] = r->residual;
    out[VR_sigma_min] = r->sigma_min;
    m->data.i[VR_ik_iterations] = r->iterations;
    m->data.i[VR_phase] = phase;
    m->data.i[VR_status] = r->status;
    m->data.b[VR_done] = phase == PHASE_DONE ? 1 : 0;
}

/* The reference at time t: every output. */
static FmuStatus reference_at(ModelInstance *m, double t) {
    ModelData *d = &m->data.model;
    const ModelPlan *plan = &m->data.plan;
    const double *q_home = &m->data.r[VR_q_home];
    const int phase = timeline_phase(&plan->tl, t);
    Reference ref;
    IkResult r;
    FmuStatus status = FMU_OK;
    if (phase == PHASE_DRAW) {
        cartesian(d, plan, t, &ref, &r);
        status = report(m, t, ref.p, &r);
    } else {
        if (phase == PHASE_APPROACH)
            joint_quintic(q_home, plan->q_start, plan->tl.t_draw - plan->tl.t0, t - plan->tl.t0, ref.q, ref.dq,
                          ref.ddq);
        else if (phase == PHASE_RETURN)
            joint_quintic(plan->q_end, q_home, plan->tl.t_done - plan->tl.t_return, t - plan->tl.t_return, ref.q,
                          ref.dq, ref.ddq);
        else joint_quintic(q_home, q_home, 1.0, 0.0, ref.q, ref.dq, ref.ddq);
        joint_space(d, &ref, &r);
        if (d->reported) status = report(m, t, ref.p, &r);
    }
    write_outputs(m, phase, &ref, &r);
    return status;
}

/* --------------------------------------------------------------------------------- FMI callbacks */

FmuStatus model_initialize(ModelInstance *m) {
    ModelData *d = &m->data.model;
    ModelPlan *plan = &m->data.plan;
    FmuStatus status = build_path(m, &plan->path);
    if (status == FMU_OK) status = shape_path(m, &plan->path);
    if (status != FMU_OK) return status;
    timeline_make(&plan->tl, m->data.time, m->data.r[VR_T_approach], m->data.r[VR_dwell], path_duration(&plan->path),
                  m->data.r[VR_T_return]);
    d->reported = 0;
    status = check_plan(m);
    if (status == FMU_ERROR) return status;
    status = reference_at(m, m->data.time);
    /* a warning was logged; initialization itself succeeded (the layer needs FMU_OK to go on) */
    return status == FMU_WARNING ? FMU_OK : status;
}

FmuStatus model_step(ModelInstance *m, double t, double h) { return reference_at(m, t + h); }

/* MRobotArm: the arm's equations behind the shared FMI layer. */
#include <math.h>

#include "fmu_instance.h"
#include "substeps.h"

FmuStatus model_apply_parameters(ModelInstance *m) {
    MRobotParams p;
    int bad;
    const char *why;
    mrobot_params_from_array(&p, &m->data.r[VR_L1]);
    why = mrobot_check_params(&p, &bad);
    if (why) return fmu_require(m, 0, (unsigned)(VR_L1 + bad), why);
    m->data.model.p = p;
    return FMU_OK;
}

/* Outputs and state derivatives from the state, with the acceleration under the torque input now
 * applied: after a step in Co-Simulation, at any time, state and torque in Model Exchange. */
static FmuStatus update_outputs(ModelInstance *m) {
    ModelData *d = &m->data.model;
    double *r = m->data.r, E[2];
    for (int k = 0; k < 3; k++) {
        r[VR_q + k] = d->q[k];
        r[VR_dq + k] = d->dq[k];
    }
    if (!mrobot_forward_dynamics(&d->p, d->q, d->dq, &r[VR_tau], &r[VR_ddq])) {
        fmu_error(m, "M(q) is not positive definite at q = (%g, %g, %g) rad", d->q[0], d->q[1], d->q[2]);
        return FMU_ERROR;
    }
    for (int k = 0; k < 3; k++) {
        r[VR_der_q + k] = d->dq[k];
        r[VR_der_dq + k] = r[VR_ddq + k];
    }
    mrobot_fk(&d->p, d->q, &r[VR_p]);
    mrobot_energy(&d->p, d->q, d->dq, E);
    r[VR_E_kin] = E[0];
    r[VR_E_pot] = E[1];
    r[VR_E_total] = E[0] + E[1];
    return FMU_OK;
}

FmuStatus model_initialize(ModelInstance *m) {
    for (int k = 0; k < 3; k++) {
        m->data.model.q[k] = m->data.r[VR_q0 + k];
        m->data.model.dq[k] = m->data.r[VR_dq0 + k];
    }
    return update_outputs(m);
}

FmuStatus model_step(ModelInstance *m, double t, double h) {
    ModelData *d = &m->data.model;
    long n;
    double hs;
    if (fmu_substeps(m, t, h, VR_h_int, &n) != FMU_OK) return FMU_DISCARD;
    hs = h / (double)n;
    for (long k = 0; k < n; k++) {
        if (!mrobot_rk4_step(&d->p, d->q, d->dq, &m->data.r[VR_tau], hs)) {
            fmu_error(m, "integration failed near t = %.9g s (non-finite state or singular M)", t + (double)k * hs);
            return FMU_ERROR;
        }
    }
    return update_outputs(m);
}

/* Model Exchange: the state vector is (q[1..3], dq[1..3]), as variables.toml lists the states. */
void model_get_states(const ModelInstance *m, double x[]) {
    for (int k = 0; k < 3; k++) {
        x[k] = m->data.model.q[k];
        x[3 + k] = m->data.model.dq[k];
    }
}

void model_set_states(ModelInstance *m, const double x[]) {
    for (int k = 0; k < 3; k++) {
        m->data.model.q[k] = x[k];
        m->data.model.dq[k] = x[3 + k];
    }
}

FmuStatus model_evaluate(ModelInstance *m) { return update_outputs(m); }

/* Pendulum: one joint, J q'' = tau - b q' - m g l sin(q), RK4 sub-steps with the torque held. */
#include <math.h>

#include "fmu_instance.h"
#include "substeps.h"

FmuStatus model_apply_parameters(ModelInstance *m) {
    const double *r = m->data.r;
    const double J = r[VR_Jr] + r[VR_mass] * r[VR_length] * r[VR_length];
    if (!(J > 0.0)) return fmu_require(m, 0, VR_Jr, "the total inertia Jr + mass*length^2 must be positive");
    m->data.model.J = J;
    m->data.model.mgl = r[VR_mass] * r[VR_g] * r[VR_length];
    return FMU_OK;
}

static double acceleration(const ModelInstance *m, double q, double dq) {
    const ModelData *d = &m->data.model;
    return (m->data.r[VR_tau] - m->data.r[VR_b] * dq - d->mgl * sin(q)) / d->J;
}

/* Outputs and state derivatives from the state under the torque now set. */
static void update_outputs(ModelInstance *m) {
    m->data.r[VR_q] = m->data.model.q;
    m->data.r[VR_dq] = m->data.model.dq;
    m->data.r[VR_ddq] = acceleration(m, m->data.model.q, m->data.model.dq);
    m->data.r[VR_der_q] = m->data.model.dq;
    m->data.r[VR_der_dq] = m->data.r[VR_ddq];
}

FmuStatus model_initialize(ModelInstance *m) {
    m->data.model.q = m->data.r[VR_q0];
    m->data.model.dq = m->data.r[VR_dq0];
    update_outputs(m);
    return FMU_OK;
}

static void rk4_step(ModelInstance *m, double hs) {
    ModelData *d = &m->data.model;
    const double q = d->q, w = d->dq;
    const double k1q = w, k1w = acceleration(m, q, w);
    const double k2q = w + 0.5 * hs * k1w, k2w = acceleration(m, q + 0.5 * hs * k1q, k2q);
    const double k3q = w + 0.5 * hs * k2w, k3w = acceleration(m, q + 0.5 * hs * k2q, k3q);
    const double k4q = w + hs * k3w, k4w = acceleration(m, q + hs * k3q, k4q);
    d->q = q + hs / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q);
    d->dq = w + hs / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w);
}

FmuStatus model_step(ModelInstance *m, double t, double h) {
    long n;
    if (fmu_substeps(m, t, h, VR_h_int, &n) != FMU_OK) return FMU_DISCARD;
    for (long k = 0; k < n; k++) rk4_step(m, h / (double)n);
    update_outputs(m);
    return FMU_OK;
}

/* Model Exchange: the state vector is (q, dq), as variables.toml lists the states. */
void model_get_states(const ModelInstance *m, double x[]) {
    x[0] = m->data.model.q;
    x[1] = m->data.model.dq;
}

void model_set_states(ModelInstance *m, const double x[]) {
    m->data.model.q = x[0];
    m->data.model.dq = x[1];
}

FmuStatus model_evaluate(ModelInstance *m) {
    update_outputs(m);
    return FMU_OK;
}

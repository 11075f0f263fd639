/* TestCounter: an exact integrator with bookkeeping outputs, for the master's scheduling tests. */
#include "fmu_instance.h"

FmuStatus model_apply_parameters(ModelInstance *m) {
    (void)m; /* every parameter is valid; the layer already refused non-finite values */
    return FMU_OK;
}

static void update_outputs(ModelInstance *m) {
    double *r = m->data.r;
    r[VR_x] = m->data.model.x;
    r[VR_y] = r[VR_gain] * r[VR_u];
    m->data.i[VR_n_steps] = (int)m->data.model.n_steps;
    m->data.i[VR_k_out] = m->data.i[VR_k_in];
    m->data.b[VR_b_out] = m->data.b[VR_b_in];
}

FmuStatus model_initialize(ModelInstance *m) {
    m->data.model.x = m->data.r[VR_x0];
    m->data.model.n_steps = 0;
    m->data.r[VR_t_end] = m->data.time;
    m->data.r[VR_h_last] = 0.0;
    m->data.r[VR_u_used] = m->data.r[VR_u];
    update_outputs(m);
    return FMU_OK;
}

FmuStatus model_step(ModelInstance *m, double t, double h) {
    double *r = m->data.r;
    if (r[VR_fail_at] >= 0.0 && t + h > r[VR_fail_at]) {
        fmu_error(m, "TestCounter: step from t = %.9g s to %.9g s passes fail_at = %g s: failing on purpose", t, t + h,
                  r[VR_fail_at]);
        return FMU_ERROR;
    }
    if (r[VR_max_step] > 0.0 && h > r[VR_max_step])
        return fmu_discard_step(m, t, h, "TestCounter: longer than max_step");
    /* exact for an input held over the step */
    m->data.model.x += r[VR_gain] * r[VR_u] * h;
    m->data.model.n_steps++;
    r[VR_t_end] = t + h;
    r[VR_h_last] = h;
    r[VR_u_used] = r[VR_u];
    update_outputs(m);
    if (r[VR_warn_at] >= 0.0 && t + h > r[VR_warn_at]) {
        fmu_warning(m, "TestCounter: step to t = %.9g s passes warn_at = %g s: taken, with a warning on purpose", t + h,
                    r[VR_warn_at]);
        return FMU_WARNING;
    }
    return FMU_OK;
}

#ifdef FMI3_SCHEDULED_EXECUTION
/* count_clock's partition: the step from the previous activation (the instance's time) to t. */
FmuStatus model_activate_partition(ModelInstance *m, int clock, double t, int inputs_set) {
    (void)clock, (void)inputs_set;
    if (!(t >= m->data.time)) {
        fmu_error(m, "%s: t = %.17g s is before the previous activation at %.17g s", fmu_function(m), t, m->data.time);
        return FMU_DISCARD;
    }
    return model_step(m, m->data.time, t - m->data.time);
}
#endif

/* TestTerminate: the ramp rate * t, ending the simulation at t_end_request (fmu_request_termination). */
#include "fmu_instance.h"

FmuStatus model_apply_parameters(ModelInstance *m) {
    (void)m;
    return FMU_OK;
}

FmuStatus model_initialize(ModelInstance *m) {
    m->data.r[VR_y] = m->data.r[VR_rate] * m->data.time;
    return FMU_OK;
}

/* A step that reaches t_end_request is taken up to it (one that starts after it ends at once). */
FmuStatus model_step(ModelInstance *m, double t, double h) {
    const double t_end = m->data.r[VR_t_end_request];
    double reached = t + h;
    if (reached >= t_end) {
        reached = t_end > t ? t_end : t;
        fmu_request_termination(m, reached, "t_end_request reached");
    }
    m->data.r[VR_y] = m->data.r[VR_rate] * reached;
    return FMU_OK;
}

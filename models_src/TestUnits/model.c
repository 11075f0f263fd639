/* TestUnits: outputs in deg, mm, degC and N.m (lines in time), inputs in rad, m, K and N.m passed on. */
#include "fmu_instance.h"

FmuStatus model_apply_parameters(ModelInstance *m) {
    (void)m; /* no parameters */
    return FMU_OK;
}

/* The outputs at time t and the inputs the last step was taken with. */
static FmuStatus update_outputs(ModelInstance *m, double t) {
    double *r = m->data.r;
    r[VR_angle] = 30.0 + 90.0 * t;
    r[VR_length] = 250.0 + 100.0 * t;
    r[VR_temperature] = 20.0 + 5.0 * t;
    r[VR_torque] = 1.5 + 0.5 * t;
    r[VR_angle_used] = r[VR_angle_in];
    r[VR_length_used] = r[VR_length_in];
    r[VR_temperature_used] = r[VR_temperature_in];
    r[VR_torque_used] = r[VR_torque_in];
    return FMU_OK;
}

FmuStatus model_initialize(ModelInstance *m) { return update_outputs(m, m->data.time); }

FmuStatus model_step(ModelInstance *m, double t, double h) { return update_outputs(m, t + h); }

/* TestSignal: step, quintic smooth step or sine, with exact derivatives, evaluated at the FMU time. */
#include <math.h>

#include "fmu_instance.h"

FmuStatus model_apply_parameters(ModelInstance *m) {
    (void)m; /* ranges are checked by the layer (min/max/positive in variables.toml) */
    return FMU_OK;
}

/* s(t) and its derivatives for the chosen shape, tau = time since t_start. */
static void shape(const ModelInstance *m, double tau, double s[3]) {
    const double *r = m->data.r;
    s[0] = s[1] = s[2] = 0.0;
    if (tau < 0.0) return;
    switch (m->data.i[VR_kind]) {
    case 0: s[0] = 1.0; break;
    case 1: {
        const double T = r[VR_duration], x = tau >= T ? 1.0 : tau / T;
        if (tau >= T) {
            s[0] = 1.0;
            break;
        }
        /* 10x^3 - 15x^4 + 6x^5: zero rate and acceleration at both ends */
        s[0] = x * x * x * (10.0 + x * (-15.0 + 6.0 * x));
        s[1] = 30.0 * x * x * (1.0 - x) * (1.0 - x) / T;
        s[2] = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / (T * T);
        break;
    }
    default: {
        const double w = 6.283185307179586 * r[VR_frequency]; /* 2 pi f */
        s[0] = sin(w * tau);
        s[1] = w * cos(w * tau);
        s[2] = -w * w * sin(w * tau);
        break;
    }
    }
}

static FmuStatus update_outputs(ModelInstance *m, double t) {
    double *r = m->data.r, s[3];
    shape(m, t - r[VR_t_start], s);
    r[VR_y] = r[VR_offset] + r[VR_amplitude] * s[0];
    r[VR_dy] = r[VR_amplitude] * s[1];
    r[VR_ddy] = r[VR_amplitude] * s[2];
    return FMU_OK;
}

FmuStatus model_initialize(ModelInstance *m) { return update_outputs(m, m->data.time); }

FmuStatus model_step(ModelInstance *m, double t, double h) { return update_outputs(m, t + h); }

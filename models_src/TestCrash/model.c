/* TestCrash: an exact integrator whose process dies of SIGSEGV at a time set in the environment. */
#include <signal.h>
#include <stdlib.h>

#include "fmu_instance.h"

FmuStatus model_apply_parameters(ModelInstance *m) {
    (void)m; /* no parameters */
    return FMU_OK;
}

FmuStatus model_initialize(ModelInstance *m) {
    const char *crash_at = getenv("MROBOT_TEST_CRASH_AT");
    m->data.model.x = 0.0;
    m->data.model.crash_at = crash_at ? atof(crash_at) : -1.0;
    m->data.r[VR_x] = 0.0;
    return FMU_OK;
}

FmuStatus model_step(ModelInstance *m, double t, double h) {
    if (m->data.model.crash_at >= 0.0 && t + h > m->data.model.crash_at) {
        fmu_error(m, "TestCrash: step from t = %.9g s passes MROBOT_TEST_CRASH_AT = %g s: crashing on purpose", t,
                  m->data.model.crash_at);
        raise(SIGSEGV);
    }
    m->data.model.x += m->data.r[VR_u] * h; /* exact for an input held over the step */
    m->data.r[VR_x] = m->data.model.x;
    return FMU_OK;
}

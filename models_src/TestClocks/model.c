/* TestClocks: a partition per input clock kind, each counting its activations (variables.toml). */
#include "fmu_instance.h"

FmuStatus model_apply_parameters(ModelInstance *m) {
    if (m->data.i[VR_countdown_every] >= 1) return FMU_OK; /* the layer already refused non-finite reals */
    fmu_error(m, "%s: countdown_every = %d is not allowed: it must be at least 1", fmu_function(m),
              m->data.i[VR_countdown_every]);
    return FMU_ERROR;
}

FmuStatus model_initialize(ModelInstance *m) {
    double *r = m->data.r;
    int *i = m->data.i;
    r[VR_u_sum] = 0.0;
    i[VR_n_periodic] = i[VR_n_tunable] = i[VR_n_changing] = i[VR_n_countdown] = i[VR_n_trigger] = i[VR_n_fixed] = 0;
    r[VR_t_periodic] = r[VR_t_tunable] = r[VR_t_changing] = r[VR_t_countdown] = r[VR_t_trigger] = r[VR_t_fixed] = -1.0;
    return FMU_OK;
}

/* The Co-Simulation build has no clocks: a step changes nothing. */
FmuStatus model_step(ModelInstance *m, double t, double h) {
    (void)m, (void)t, (void)h;
    return FMU_OK;
}

#ifdef FMI3_SCHEDULED_EXECUTION
/* One activation of a clock: its count and latest time, refused if before the latest. */
static FmuStatus count(ModelInstance *m, unsigned n, unsigned latest, double t) {
    if (m->data.i[n] > 0 && !(t >= m->data.r[latest])) {
        fmu_error(m, "%s: t = %.17g s is before %s = %.17g s", fmu_function(m), t, fmu_real_name(latest),
                  m->data.r[latest]);
        return FMU_DISCARD;
    }
    m->data.i[n]++;
    m->data.r[latest] = t;
    return FMU_OK;
}

FmuStatus model_activate_partition(ModelInstance *m, int clock, double t, int inputs_set) {
    (void)inputs_set;
    int *i = m->data.i;
    FmuStatus status;
    switch (clock) {
    case CLOCK_periodic_clock:
        status = count(m, VR_n_periodic, VR_t_periodic, t);
        if (status == FMU_OK && (i[VR_n_periodic] - 1) % i[VR_countdown_every] == 0)
            fmu_clock_start(m, CLOCK_countdown_clock, m->data.r[VR_countdown_delay]);
        return status;
    case CLOCK_tunable_clock: return count(m, VR_n_tunable, VR_t_tunable, t);
    case CLOCK_changing_clock:
        status = count(m, VR_n_changing, VR_t_changing, t);
        if (status == FMU_OK)
            fmu_clock_start(m, CLOCK_changing_clock, (i[VR_n_changing] + 1) * m->data.r[VR_T_changing]);
        return status;
    case CLOCK_countdown_clock: return count(m, VR_n_countdown, VR_t_countdown, t);
    case CLOCK_fixed_clock: return count(m, VR_n_fixed, VR_t_fixed, t);
    default:
        status = count(m, VR_n_trigger, VR_t_trigger, t);
        if (status == FMU_OK) m->data.r[VR_u_sum] += m->data.r[VR_u];
        return status;
    }
}
#endif

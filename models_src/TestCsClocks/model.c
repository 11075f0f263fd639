/* TestCsClocks: the clocks of variables.toml. alarm_clock is the model's: model_step ticks it
 * at k*T_alarm and stops there for the importer's Event Mode (early return inside the step, or at
 * its end); without Event Mode the alarms are counted inside the step. The input clocks' activations
 * are computed on the next get (model_outputs) from the values the last event update committed, and
 * committed by the update (model_update_discrete_states). */
#include "fmu_instance.h"

FmuStatus model_apply_parameters(ModelInstance *m) {
    (void)m; /* T_alarm > 0 is checked by the core (positive in variables.toml) */
    return FMU_OK;
}

FmuStatus model_initialize(ModelInstance *m) {
    double *r = m->data.r;
    int *i = m->data.i;
    r[VR_ramp] = r[VR_rate] * m->data.time;
    i[VR_alarm_count] = i[VR_n_samples] = i[VR_n_triggers] = 0;
    i[VR_n_fixed] = i[VR_n_tunable] = i[VR_n_changing] = i[VR_n_countdown] = i[VR_n_echo] = 0;
    r[VR_alarm_time] = r[VR_sampled] = r[VR_trigger_sum] = 0.0;
    m->data.model = (ModelData){0};
    return FMU_OK;
}

/* The input clocks' clocked outputs: those committed, and an active clock's activation on top. */
FmuStatus model_outputs(ModelInstance *m) {
    double *r = m->data.r;
    int *i = m->data.i;
    const ModelData *c = &m->data.model;
    const int sample = fmu_clock_active(m, CLOCK_sample_clock), trigger = fmu_clock_active(m, CLOCK_trigger_clock);
    r[VR_sampled] = sample ? r[VR_u] : c->sampled;
    i[VR_n_samples] = c->n_samples + sample;
    r[VR_trigger_sum] = c->trigger_sum + (trigger ? r[VR_trigger_u] : 0.0);
    i[VR_n_triggers] = c->n_triggers + trigger;
    i[VR_n_fixed] = c->n_fixed + fmu_clock_active(m, CLOCK_fixed_clock);
    i[VR_n_tunable] = c->n_tunable + fmu_clock_active(m, CLOCK_tunable_clock);
    i[VR_n_changing] = c->n_changing + fmu_clock_active(m, CLOCK_changing_clock);
    i[VR_n_countdown] = c->n_countdown + fmu_clock_active(m, CLOCK_countdown_clock);
    i[VR_n_echo] = c->n_echo + fmu_clock_active(m, CLOCK_echo_clock);
    return FMU_OK;
}

/* One alarm at the k-th tick (the clock ticked for the importer when it handles events). */
static void alarm(ModelInstance *m, int k, int tick) {
    m->data.i[VR_alarm_count] = k;
    m->data.r[VR_alarm_time] = k * m->data.r[VR_T_alarm];
    if (tick) fmu_tick_output_clock(m, CLOCK_alarm_clock);
}

FmuStatus model_step(ModelInstance *m, double t, double h) {
    double *r = m->data.r;
    const double t_end = t + h, close = 1e-9 * h; /* an alarm this close to the end is at the end */
    int k = m->data.i[VR_alarm_count] + 1;
    m->data.cs_clocks[CLOCK_alarm_clock] = 0; /* a tick the importer left unhandled is over */
    r[VR_ramp] = r[VR_rate] * t_end;
    for (; k * r[VR_T_alarm] <= t_end + close; k++) {
        const double at = k * r[VR_T_alarm] < t_end - close ? k * r[VR_T_alarm] : t_end;
        if (fmu_returns_at_events(m)) { /* the importer reads the clock in Event Mode, at its time */
            alarm(m, k, 1);
            r[VR_ramp] = r[VR_rate] * at;
            fmu_return_at_event(m, at);
            return FMU_OK;
        }
        alarm(m, k, 0);
    }
    return FMU_OK;
}

/* The event's update: the active input clocks' activations committed (the output clock's values
 * were computed by the step); the next interval of changing_clock after its tick, a countdown at
 * sample_clock's odd activations (the 1st, 3rd, ...), and echo_clock's at an alarm. */
FmuStatus model_update_discrete_states(ModelInstance *m, FmuEventUpdate *update) {
    const double *r = m->data.r;
    const int *i = m->data.i;
    model_outputs(m);
    m->data.model = (ModelData){r[VR_sampled],   i[VR_n_samples],  r[VR_trigger_sum], i[VR_n_triggers], i[VR_n_fixed],
                                i[VR_n_tunable], i[VR_n_changing], i[VR_n_countdown], i[VR_n_echo]};
    if (fmu_clock_active(m, CLOCK_changing_clock))
        fmu_clock_start(m, CLOCK_changing_clock, (i[VR_n_changing] + 1) * r[VR_T_changing]);
    if (fmu_clock_active(m, CLOCK_sample_clock) && i[VR_n_samples] % 2 == 1)
        fmu_clock_start(m, CLOCK_countdown_clock, r[VR_countdown_delay]);
    if (fmu_clock_active(m, CLOCK_alarm_clock) && r[VR_echo_delay] > 0.0)
        fmu_clock_start(m, CLOCK_echo_clock, r[VR_echo_delay]);
    update->next_event_time_defined = 0;
    return FMU_OK;
}

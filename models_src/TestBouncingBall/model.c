/* TestBouncingBall: free fall h' = v, v' = -g between events; a bounce where h reaches 0 falling,
 * the kick at t_kick, and the end of the simulation at the first bounce that rebounds lower than
 * h_min. The event handling (events_at) is the same in both interfaces: Model Exchange calls it from
 * the event update at the importer's event, Co-Simulation at each event's exact time in its step
 * (telling the importer of it, fmu_intermediate_update), or, in FMI 3.0 with the importer's event
 * mode and early return, from the event update after the step stopped there. */
#include <math.h>

#include "fmu_instance.h"

FmuStatus model_apply_parameters(ModelInstance *m) {
    (void)m; /* ranges are checked by the core (min/max/positive in variables.toml) */
    return FMU_OK;
}

static void derivatives(ModelInstance *m) {
    double *r = m->data.r;
    r[VR_der_h] = r[VR_v];
    r[VR_der_v] = -r[VR_g];
}

FmuStatus model_initialize(ModelInstance *m) {
    double *r = m->data.r;
    r[VR_h] = r[VR_h0];
    r[VR_v] = 0.0;
    m->data.i[VR_bounces] = 0;
    m->data.model.kicked = r[VR_t_kick] < m->data.time; /* a kick before the start never comes */
    m->data.model.marked = 0;
    m->data.i[VR_marks] = 0;
    derivatives(m);
    return FMU_OK;
}

/* Is the kick or a bounce (on the ground, not rising) due at time t? */
static int event_due(const ModelInstance *m, double t) {
    const double *r = m->data.r;
    return (!m->data.model.kicked && t >= r[VR_t_kick]) || (r[VR_h] <= 0.0 && r[VR_v] <= 0.0);
}

/* The events due at time t: the kick, then a bounce (on the ground, not rising); 1 when the
 * velocity jumped. A bounce rebounding lower than h_min ends the simulation. */
static int events_at(ModelInstance *m, double t) {
    double *r = m->data.r;
    int jumped = 0;
    if (!m->data.model.kicked && t >= r[VR_t_kick]) {
        r[VR_v] += r[VR_dv_kick];
        m->data.model.kicked = 1;
        jumped = 1;
        fmu_event(m, "%s: kick at t = %.17g s", fmu_function(m), t);
    }
    if (event_due(m, t)) { /* the kick done: a bounce */
        const double rebound = -r[VR_e] * r[VR_v];
        r[VR_h] = 0.0;
        r[VR_v] = rebound;
        m->data.i[VR_bounces] += 1;
        m->data.model.marked = 0;
        jumped = 1;
        if (rebound * rebound / (2.0 * r[VR_g]) < r[VR_h_min])
            fmu_request_termination(m, t, "the rebound height is below h_min");
    }
    return jumped;
}

/* Time from height h >= 0 at velocity v to the ground: the later root of h + v s - g s^2 / 2. */
static double time_to_ground(double h, double v, double g) { return (v + sqrt(fmax(0.0, v * v + 2.0 * g * h))) / g; }

/* Free fall solved exactly from event to event (the kick, each bounce), up to t + h or the end. */
FmuStatus model_step(ModelInstance *m, double t, double h) {
    double *r = m->data.r;
    const double g = r[VR_g], t_end = t + h;
    double now = t;
    events_at(m, now); /* a kick due at the step's start */
    while (now < t_end && !fmu_termination_requested(m)) {
        const double fall = time_to_ground(r[VR_h], r[VR_v], g);
        double next = t_end;
        if (!m->data.model.kicked && r[VR_t_kick] < next) next = r[VR_t_kick];
        if (now + fall <= next) { /* the ground first: land exactly on it */
            r[VR_v] -= g * fall;
            r[VR_h] = 0.0;
            now += fall;
        } else {
            const double s = next - now;
            r[VR_h] = fmax(0.0, r[VR_h] + r[VR_v] * s - 0.5 * g * s * s);
            r[VR_v] -= g * s;
            now = next;
        }
        if (event_due(m, now)) {
            fmu_intermediate_update(m, now);
            if (fmu_returns_at_events(m)) { /* the importer handles it in Event Mode */
                fmu_return_at_event(m, now);
                break;
            }
        }
        events_at(m, now);
    }
    derivatives(m);
    return FMU_OK;
}

/* ------------------------------------------------------------------------------- Model Exchange */

void model_get_states(const ModelInstance *m, double x[]) {
    x[0] = m->data.r[VR_h];
    x[1] = m->data.r[VR_v];
}

void model_set_states(ModelInstance *m, const double x[]) {
    m->data.r[VR_h] = x[0];
    m->data.r[VR_v] = x[1];
}

FmuStatus model_evaluate(ModelInstance *m) {
    derivatives(m);
    return FMU_OK;
}

/* Falling below h_mark, not yet marked in this fall: a step event (Model Exchange only). */
static int mark_due(const ModelInstance *m) {
    const double *r = m->data.r;
    return !m->data.model.marked && r[VR_h] < r[VR_h_mark] && r[VR_v] < 0.0;
}

int model_completed_integrator_step(const ModelInstance *m) { return mark_due(m); }

/* The event at the current time: a mark due (a step event, or with another event) counted, then
 * the kick and a bounce; a bounce starts a new fall, to be marked again. */
FmuStatus model_update_discrete_states(ModelInstance *m, FmuEventUpdate *update) {
    if (mark_due(m)) {
        m->data.model.marked = 1;
        m->data.i[VR_marks] += 1;
        fmu_event(m, "%s: below h_mark at t = %.17g s", fmu_function(m), m->data.time);
    }
    update->states_changed = events_at(m, m->data.time);
    derivatives(m); /* (Co-Simulation: the outputs follow the event, as after a step) */
    update->next_event_time_defined = !m->data.model.kicked;
    update->next_event_time = m->data.model.kicked ? 0.0 : m->data.r[VR_t_kick];
    return FMU_OK;
}

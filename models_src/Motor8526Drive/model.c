/* Motor8526Drive: current, velocity and position loops of one geared joint drive.
 *
 * Schedule. The loops run on absolute time: current-loop tick k is at t_start + k*T_current, where
 * t_start is the time of initialization, computed from k each time and never accumulated, so it
 * cannot drift. The velocity and position loops run on the ticks whose index is a multiple of
 * T_velocity / T_current and T_position / T_current. A step from t to t + h runs the ticks in
 * [t, t + h): any h > 0 is taken, variable, rounded, a sliver or many periods long. An importer's
 * time lands a few ulp off a tick (t += h rounds, n*h is not n times the tick): a time within the
 * tick window of a tick (TICK_WINDOW_PERIODS of T_current plus TICK_WINDOW_OF_TIME of |t|) is taken
 * to be that tick, so a rounded t or h neither adds nor drops a tick. A tick at the end of a step
 * runs at the start of the next one.
 *
 * Each loop samples at its tick and its new output takes effect at its NEXT tick: the one-sample
 * computation delay of a real drive. Feedforward is added where the hardware would add it, after
 * the delay: velocity command = v_position + dq_ref, i_ref = limit(i_velocity + i_ff). The current
 * loop feeds the back-EMF Ke*omega forward, and (voltage_feedforward) the voltage that brings the
 * current to the feedforward current tau_ff/(N*eta*Kt) of two ticks ahead: computed at a tick and
 * applied from the next one, it is the exact inverse of the electrical step from the current the
 * feedforward voltages give at the next tick. So the feedforward current reaches the joint with
 * neither the current loop's lag nor its delay (a jump: within two ticks, or as fast as V_bus
 * allows), and i_ff in i_ref is that model current: the PI corrects only what departs from it.
 *
 * Fine interpolation. The references come from a slower source (period T_reference). A reference
 * sample is the set of inputs q_ref, dq_ref, ddq_ref, tau_ff that arrives at a communication point
 * with any of them changed; it is the reference at that point. At each tick the drive carries the
 * latest sample forward to the tick's time (interpolation: 0 holds it; 1 linear: q_ref + dq_ref*s,
 * dq_ref + ddq_ref*s, tau_ff + its rate*s; 2 cubic: the Taylor polynomials to third order in q_ref,
 * with the jerk), s the time since the sample, at most T_reference + 2 T_current. The jerk and the rate of tau_ff
 * come from the change since the previous sample; a change that does not continue the previous
 * rate (a jump, the start of a motion, a sample after a gap of more than 1.5 T_reference) is held,
 * not extrapolated, and a reference period without a new sample (the source resting) ends them.
 * The position and velocity ticks see the carried q_ref and dq_ref, the current ticks the carried
 * tau_ff (two ticks ahead for the voltage feedforward). At initialization the current is preset to i_ff with the voltage that holds it,
 * so the torque equals tau_ff from the start.
 *
 * Inside a step the joint is seen through its encoder inputs, held: omega = N*dq_meas for the
 * back-EMF, and q_meas + dq_meas*(time since the step began) for a position tick inside the step.
 * Between two events (ticks and the step's ends), with u and omega held, L di/dt + R i = u - Ke*omega
 * has the exact solution used below (no Euler error), and the exact integral of i, whose mean over
 * the step gives the output torque. A whole period uses the coefficients derived once; a part of a
 * period (a step that does not end on a tick) uses coefficients for its own length. Where every
 * communication point is a tick, the arithmetic is the one of a plain tick counter.
 *
 * Limits: |u| <= V_bus, |i_ref| <= i_max. Anti-windup by conditional integration: an integrator
 * holds while its limited output is pushed further into the limit.
 */
#include <math.h>

#include "fmu_instance.h"
#include "substeps.h"

/* The tick window: wide enough for the slivers importers leave beside a tick (a step of 1e-13 s
 * to land on an event or a stop time, the rounding of t += h: 1e-13 s in 1 s of 50 us steps,
 * 1e-12 s in 10 s of 1 ms steps) and for what such slivers add up to when the importer then goes
 * on from where it landed (1e-13 s every 97 steps of 0.2 ms for 12 s: 6e-11 s); narrow enough to be
 * no time for the loops. A point within it is the tick, not yet run: a communication point 1e-13 s
 * past a tick must not see that tick (its outputs would be one tick ahead of the same point
 * without the sliver), and a reference sample set there is the tick's. 1e-5 of a period (5e-10 s
 * at 50 us, 1e-6 of L/R) is far below any step an importer means (a step of 1e-9 s is a step);
 * 1e-12 |t| is 4500 ulp of t, 2e-8 of a period at 1 s. It never exceeds a quarter period, so that
 * even at huge times no two ticks share a window. */
#define TICK_WINDOW_PERIODS     1e-5
#define TICK_WINDOW_OF_TIME     1e-12
#define TICK_WINDOW_MAX_PERIODS 0.25

/* A rate from the change between two reference samples is extrapolated with only if the samples are
 * at most MAX_SAMPLE_GAP reference periods apart and the rate is at most SMOOTH_RATE_GROWTH times
 * the one the change before gave. A smooth reference passes (its rate grows by (k+1)/k from rest
 * and by 1 + O(T_reference) in motion); a jump gives a rate of jump/T_reference, far above. */
#define MAX_SAMPLE_GAP     1.5
#define SMOOTH_RATE_GROWTH 4.0

enum { MODE_TORQUE = 0, MODE_VELOCITY = 1, MODE_POSITION = 2 };
enum { INTERPOLATION_HOLD = 0, INTERPOLATION_LINEAR = 1, INTERPOLATION_CUBIC = 2 };

static double limit(double x, double bound) { return x > bound ? bound : (x < -bound ? -bound : x); }

/* Number of base ticks in `period`, or 0 if it is not a whole multiple of `base`. */
static long long whole_ticks(double period, double base) {
    const double ratio = period / base;
    const double n = floor(ratio + 0.5);
    if (n < 1.0 || n > 1e12 || fabs(ratio - n) > 1e-9 * ratio) return 0;
    return (long long)n;
}

/* The exact electrical step over a time T; 1 - exp(-T/tau) through expm1: exact to rounding even
 * for T << L/R. */
static ElectricalStep electrical_step(double T, double R, double L) {
    const double tau_e = L / R;
    ElectricalStep s;
    s.decay = exp(-T / tau_e);
    s.admittance = -expm1(-T / tau_e) / R;
    s.charge_per_i = -expm1(-T / tau_e) * tau_e;
    s.charge_per_v = (T - s.charge_per_i) / R;
    return s;
}

FmuStatus model_apply_parameters(ModelInstance *m) {
    ModelData *d = &m->data.model;
    const double *r = m->data.r;
    const double Tc = r[VR_T_current];
    const long long nv = whole_ticks(r[VR_T_velocity], Tc), np = whole_ticks(r[VR_T_position], Tc);
    const int mode = m->data.i[VR_mode], interpolation = m->data.i[VR_interpolation];
    if (!nv) return fmu_require(m, 0, VR_T_velocity, "it must be a whole multiple of T_current");
    if (!np) return fmu_require(m, 0, VR_T_position, "it must be a whole multiple of T_current");
    if (mode < MODE_TORQUE || mode > MODE_POSITION) {
        fmu_error(m, "mode = %d is not allowed: 0 torque, 1 velocity, 2 position", mode);
        return FMU_ERROR;
    }
    if (interpolation < INTERPOLATION_HOLD || interpolation > INTERPOLATION_CUBIC) {
        fmu_error(m, "interpolation = %d is not allowed: 0 hold, 1 linear, 2 cubic", interpolation);
        return FMU_ERROR;
    }
    d->ticks_velocity = nv;
    d->ticks_position = np;
    d->per_tick = electrical_step(Tc, r[VR_R], r[VR_L]);
    d->k_tau = r[VR_N] * r[VR_eta] * r[VR_Kt];
    return FMU_OK;
}

/* The back-EMF Ke*N*dq_meas, held over a step or until the next current-loop activation [V]. */
static double back_emf(const ModelInstance *m) { return m->data.r[VR_Ke] * m->data.r[VR_N] * m->data.r[VR_dq_meas]; }

static void write_outputs(ModelInstance *m, double mean_current) {
    const ModelData *d = &m->data.model;
    double *r = m->data.r;
    r[VR_tau] = d->k_tau * mean_current;
    r[VR_i] = d->i;
    r[VR_i_ref] = d->i_ref;
    r[VR_u] = d->current.applied;
    r[VR_omega_m] = r[VR_N] * r[VR_dq_meas];
}

/* ------------------------------------------------------------------ the schedule on absolute time */

static double tick_time(const ModelInstance *m, long long k) {
    return m->data.model.t_start + (double)k * m->data.r[VR_T_current];
}

static double tick_window(const ModelInstance *m, double t) {
    const double Tc = m->data.r[VR_T_current];
    const double window = TICK_WINDOW_PERIODS * Tc + TICK_WINDOW_OF_TIME * fabs(t);
    return window < TICK_WINDOW_MAX_PERIODS * Tc ? window : TICK_WINDOW_MAX_PERIODS * Tc;
}

static int is_at_tick(const ModelInstance *m, double t, double tick) { return fabs(t - tick) <= tick_window(m, t); }

/* t, or the tick if t lies within its window. */
static double onto_tick(const ModelInstance *m, double t, double tick) { return is_at_tick(m, t, tick) ? tick : t; }

/* ------------------------------------------------------------------------ the reference samples */

static void store_sample_values(ModelInstance *m, double t) {
    ReferenceSample *s = &m->data.model.sample;
    const double *r = m->data.r;
    s->time = t;
    s->q = r[VR_q_ref];
    s->dq = r[VR_dq_ref];
    s->ddq = r[VR_ddq_ref];
    s->tau = r[VR_tau_ff];
}

static void first_sample(ModelInstance *m, double t) {
    ReferenceSample *s = &m->data.model.sample;
    store_sample_values(m, t);
    s->jerk = s->tau_rate = s->jerk_seen = s->tau_rate_seen = 0.0;
    s->changes = 0;
}

static double trusted_rate(double rate, double seen_before, int changes) {
    return changes >= 2 && fabs(rate) <= SMOOTH_RATE_GROWTH * fabs(seen_before) ? rate : 0.0;
}

/* The inputs at the communication point t: a new sample if any reference input changed. */
static void take_sample_if_new(ModelInstance *m, double t) {
    ReferenceSample *s = &m->data.model.sample;
    const double *r = m->data.r;
    const double gap = t - s->time;
    double jerk, tau_rate;
    if (r[VR_q_ref] == s->q && r[VR_dq_ref] == s->dq && r[VR_ddq_ref] == s->ddq && r[VR_tau_ff] == s->tau) return;
    if (!(gap > tick_window(m, t))) { /* set again at the sample's own time: new values, same rates */
        store_sample_values(m, s->time);
        return;
    }
    jerk = (r[VR_ddq_ref] - s->ddq) / gap;
    tau_rate = (r[VR_tau_ff] - s->tau) / gap;
    s->changes = gap <= MAX_SAMPLE_GAP * r[VR_T_reference] ? (s->changes < 2 ? s->changes + 1 : 2) : 1;
    s->jerk = trusted_rate(jerk, s->jerk_seen, s->changes);
    s->tau_rate = trusted_rate(tau_rate, s->tau_rate_seen, s->changes);
    s->jerk_seen = jerk;
    s->tau_rate_seen = tau_rate;
    store_sample_values(m, t);
}

/* How the latest sample is carried forward to the time t: over at most one reference period and
 * the two ticks the feedforward looks ahead (s), and with the rates from differences only within
 * that. No new sample by then means the source published the same values again: the reference
 * rests, and the rate its last change gave no longer holds. The horizon is a function of the time
 * the reference is for, so the feedforward's target for a tick is the reference that tick sees
 * (unless a new sample comes in between); the tick window puts a tick at the horizon inside it
 * whatever the rounding of the times. */
typedef struct {
    double s;        /* [s] */
    double rates_on; /* 1 within the horizon, 0 past it */
} Carry;

static Carry carry_to(const ModelInstance *m, double t) {
    const double raw = t - m->data.model.sample.time;
    const double horizon = m->data.r[VR_T_reference] + 2.0 * m->data.r[VR_T_current];
    Carry c;
    c.s = raw < 0.0 ? 0.0 : (raw > horizon ? horizon : raw);
    c.rates_on = raw <= horizon + tick_window(m, t) ? 1.0 : 0.0;
    return c;
}

static MotionReference motion_reference(const ModelInstance *m, double t) {
    const ReferenceSample *r = &m->data.model.sample;
    const Carry c = carry_to(m, t);
    const double s = c.s;
    MotionReference out = {r->q, r->dq};
    if (m->data.i[VR_interpolation] == INTERPOLATION_LINEAR) {
        out.q += r->dq * s;
        out.dq += r->ddq * s;
    } else if (m->data.i[VR_interpolation] == INTERPOLATION_CUBIC) {
        const double jerk = c.rates_on * r->jerk;
        out.q += s * (r->dq + s * (0.5 * r->ddq + s * jerk / 6.0));
        out.dq += s * (r->ddq + s * 0.5 * jerk);
    }
    return out;
}

/* The feedforward current at t: tau_ff carried forward, over N*eta*Kt, within +-i_max. */
static double feedforward_current(const ModelInstance *m, double t) {
    const ReferenceSample *r = &m->data.model.sample;
    const Carry c = carry_to(m, t);
    const double rate = m->data.i[VR_interpolation] == INTERPOLATION_HOLD ? 0.0 : c.rates_on * r->tau_rate;
    return limit((r->tau + rate * c.s) / m->data.model.k_tau, m->data.r[VR_i_max]);
}

/* The feedforward voltage of the tick about to run, applied from the next tick on: it brings the
 * model current from where the voltage applied now takes it (at the next tick) to i_target at the
 * tick after, the exact inverse of the electrical step. */
static double feedforward_voltage(const ModelData *d, double i_target) {
    const ElectricalStep *s = &d->per_tick;
    const double i_next = s->decay * d->feedforward.i + s->admittance * d->feedforward.voltage;
    return (i_target - s->decay * i_next) / s->admittance;
}

/* The model current moves one tick on under the feedforward voltage now applied; `applied_next` is
 * what of the new feedforward voltage reaches the winding after the V_bus limit. */
static void advance_feedforward(ModelData *d, double applied_next) {
    const ElectricalStep *s = &d->per_tick;
    d->feedforward.i_last = d->feedforward.i;
    d->feedforward.i = s->decay * d->feedforward.i + s->admittance * d->feedforward.voltage;
    d->feedforward.voltage = applied_next;
}

/* ------------------------------------------------------------------------------- initialization */

/* The drive starts in the steady state of its feedforward: the current i_ff flows, the voltage that
 * holds it (R*i_ff plus the back-EMF) is applied and about to be applied again; the velocity and
 * position loops' outputs and integrators are zero. With the voltage feedforward the feedforward
 * model carries R*i_ff, otherwise the current loop's integrator. */
FmuStatus model_initialize(ModelInstance *m) {
    ModelData *d = &m->data.model;
    const double *r = m->data.r;
    const LoopState rest = {0.0, 0.0, 0.0};
    double holding;
    d->t_start = m->data.time;
    d->tick = d->velocity_tick = d->position_tick = 0;
    d->inputs_time = m->data.time;
    d->since_inputs = (Covered){0, 0.0, 0.0};
    first_sample(m, m->data.time);
    d->i = feedforward_current(m, m->data.time);
    d->i_ref = d->i;
    holding = r[VR_R] * d->i;
    d->current = d->velocity = d->position = rest;
    d->current.next = d->current.applied = limit(holding + back_emf(m), r[VR_V_bus]);
    d->feedforward.i = d->feedforward.i_last = d->i;
    d->feedforward.voltage = m->data.b[VR_voltage_feedforward] ? holding : 0.0;
    d->current.integral = m->data.b[VR_voltage_feedforward] ? 0.0 : holding;
    write_outputs(m, d->i);
    return FMU_OK;
}

/* One PI tick: the previous output takes effect, the new one is computed from error e. `ff` is the
 * feedforward the caller adds before the limit `bound`; it only enters the anti-windup decision. */
static void pi_tick(LoopState *s, double kp, double ki_T, double e, double ff, double bound) {
    const double integral = s->integral + ki_T * e;
    const double candidate = kp * e + integral + ff;
    if (fabs(candidate) <= bound || candidate * e < 0.0) s->integral = integral;
    s->applied = s->next;
    s->next = kp * e + s->integral;
}

/* The output a loop feeds the loops below it at tick k: the one it computed at its last tick before
 * k (its one-sample delay). Its tick k, if it has one, may have run already (then that output is
 * `applied`) or not yet (then it is `next`): the loops of one tick may run in any order. */
static double output_at(const LoopState *s, long long loop_next_tick, long long k) {
    return loop_next_tick > k ? s->applied : s->next;
}

/* The feedforward current at tick k in i_ref: the model current of the voltage feedforward (before or
 * after the current loop's tick k moved it on), or (without it) the feedforward current at the tick. */
static double feedforward_current_at(const ModelInstance *m, long long k) {
    const ModelData *d = &m->data.model;
    if (!m->data.b[VR_voltage_feedforward]) return feedforward_current(m, tick_time(m, k));
    return d->tick > k ? d->feedforward.i_last : d->feedforward.i;
}

/* The position loop's tick k (a multiple of ticks_position), q the joint angle then. */
static void position_loop(ModelInstance *m, long long k, double q) {
    ModelData *d = &m->data.model;
    if (m->data.i[VR_mode] == MODE_POSITION) {
        LoopState *s = &d->position;
        s->applied = s->next;
        s->next = m->data.r[VR_Kp_q] * (motion_reference(m, tick_time(m, k)).q - q);
    }
    d->position_tick = k + d->ticks_position;
}

/* The velocity loop's tick k (a multiple of ticks_velocity). */
static void velocity_loop(ModelInstance *m, long long k) {
    ModelData *d = &m->data.model;
    const double *r = m->data.r;
    const int mode = m->data.i[VR_mode];
    if (mode != MODE_TORQUE) {
        const double position = mode == MODE_POSITION ? output_at(&d->position, d->position_tick, k) : 0.0;
        const double command = motion_reference(m, tick_time(m, k)).dq + position;
        pi_tick(&d->velocity, r[VR_Kp_v], r[VR_Ki_v] * r[VR_T_velocity], command - r[VR_dq_meas],
                feedforward_current_at(m, k), r[VR_i_max]);
    }
    d->velocity_tick = k + d->ticks_velocity;
}

/* The PI on i_ref - i plus the feedforward voltage u_ff and the back-EMF emf. The PI has the first
 * claim on V_bus: the feedforward model goes on with what of u_ff is left after the limit. */
static void current_tick(ModelInstance *m, double i_ref, double u_ff, double emf) {
    ModelData *d = &m->data.model;
    const double *r = m->data.r;
    double pi;
    d->i_ref = i_ref;
    pi_tick(&d->current, r[VR_Kp_i], r[VR_Ki_i] * r[VR_T_current], i_ref - d->i, u_ff + emf, r[VR_V_bus]);
    pi = d->current.next;
    d->current.next = limit(pi + u_ff + emf, r[VR_V_bus]);
    advance_feedforward(d, u_ff == 0.0 ? 0.0 : d->current.next - pi - emf);
}

/* The current loop's tick k (the next one, d->tick), the back-EMF emf held. */
static void current_loop(ModelInstance *m, long long k, double emf) {
    ModelData *d = &m->data.model;
    const double *r = m->data.r;
    const double t = tick_time(m, k);
    const double u_ff = m->data.b[VR_voltage_feedforward]
                            ? feedforward_voltage(d, feedforward_current(m, t + 2.0 * r[VR_T_current]))
                            : 0.0;
    double i_ref = feedforward_current_at(m, k);
    if (m->data.i[VR_mode] != MODE_TORQUE) i_ref += output_at(&d->velocity, d->velocity_tick, k);
    current_tick(m, limit(i_ref, r[VR_i_max]), u_ff, emf);
    d->tick = k + 1;
}

/* Tick d->tick of the schedule, `elapsed` seconds after the step began: every loop due at it. */
static void run_tick(ModelInstance *m, double elapsed, double emf) {
    const ModelData *d = &m->data.model;
    const double *r = m->data.r;
    const long long k = d->tick;
    if (k % d->ticks_position == 0) position_loop(m, k, r[VR_q_meas] + r[VR_dq_meas] * elapsed);
    if (k % d->ticks_velocity == 0) velocity_loop(m, k);
    current_loop(m, k, emf);
}

/* ------------------------------------------------------------------------------ the steps */

static double covered_seconds(const ModelInstance *m, const Covered *c) {
    return (double)c->periods * m->data.r[VR_T_current] + c->rest;
}

/* i over one exact step `s` with the voltage now applied and the back-EMF held. */
static void advance(ModelInstance *m, const ElectricalStep *s, double emf, Covered *c) {
    ModelData *d = &m->data.model;
    const double v = d->current.applied - emf;
    c->charge += s->charge_per_i * d->i + s->charge_per_v * v;
    d->i = s->decay * d->i + s->admittance * v;
}

static void advance_period(ModelInstance *m, double emf, Covered *c) {
    advance(m, &m->data.model.per_tick, emf, c);
    c->periods++;
}

static void advance_part(ModelInstance *m, double seconds, double emf, Covered *c) {
    ElectricalStep s;
    if (!(seconds > 0.0)) return;
    s = electrical_step(seconds, m->data.r[VR_R], m->data.r[VR_L]);
    advance(m, &s, emf, c);
    c->rest += seconds;
}

/* The step from the FMU's time (where the electrical state is; the importer's t may differ from it
 * by the layer's tolerance) to t + h, cut at the ticks inside it: each piece runs from the start or
 * the tick that ran last to the next tick inside the step or to the end; then that tick runs.
 * Points within the tick window of a tick are moved onto it, so a piece between two ticks is
 * exactly one period. */
FmuStatus model_step(ModelInstance *m, double t, double h) {
    ModelData *d = &m->data.model;
    const double end = t + h;
    const double emf = back_emf(m);
    Covered covered = {0, 0.0, 0.0};
    double from = m->data.time, periods, seconds;
    int from_tick = 0; /* `from` is the tick that ran last */
    if (fmu_step_count(m, t, h, VR_T_current, &periods) != FMU_OK) return FMU_DISCARD;
    /* a sample set within the window of the next tick is the reference at that tick */
    take_sample_if_new(m, onto_tick(m, t, tick_time(m, d->tick)));
    from = onto_tick(m, from, tick_time(m, d->tick));
    for (;;) {
        const double next = tick_time(m, d->tick);
        const int runs = next < end - tick_window(m, end);
        const int to_tick = runs || is_at_tick(m, end, next);
        if (from_tick && to_tick) advance_period(m, emf, &covered);
        else advance_part(m, (to_tick ? next : end) - from, emf, &covered);
        if (!runs) break;
        run_tick(m, covered_seconds(m, &covered), emf);
        from = next;
        from_tick = 1;
    }
    seconds = covered_seconds(m, &covered);
    /* a step that lies inside one tick window covers no time: its mean current is the current */
    write_outputs(m, seconds > 0.0 ? covered.charge / seconds : d->i);
    return FMU_OK;
}

/* ------------------------------------------------------------ Scheduled Execution: the partitions */
#ifdef FMI3_SCHEDULED_EXECUTION
/* The loops as the model partitions of three periodic input clocks (current_clock every T_current,
 * velocity_clock every T_velocity, position_clock every T_position, all from the start time): an
 * activation is one tick of its loop, the tick function the steps above run. The loops of one tick
 * may be activated in any order (output_at), but every tick before it of every loop must have run.
 *
 * The inputs set before an activation are the values at its time; the first activation after a set
 * takes them: a new reference sample if the references changed, the time from which a position tick
 * extrapolates q_meas with dq_meas, and the start of the mean torque. The current loop's activation
 * also moves the winding on over the period its tick starts: the voltage applied and the back-EMF
 * are held until the next activation, so the exact solution over that period is known at the tick.
 * After it, i is the current at the end of that period and tau the mean torque over the periods since
 * the inputs were set: for an importer that sets them at its communication points, the communication
 * step, as in Co-Simulation. */

/* One loop as a clock sees it: its name, period in ticks and next tick. */
typedef struct {
    const char *name;
    long long every;
    long long next;
} LoopClock;

static LoopClock loop_clock(const ModelData *d, int clock) {
    switch (clock) {
    case CLOCK_position_clock: return (LoopClock){"position", d->ticks_position, d->position_tick};
    case CLOCK_velocity_clock: return (LoopClock){"velocity", d->ticks_velocity, d->velocity_tick};
    default: return (LoopClock){"current", 1, d->tick};
    }
}

/* The loop whose next tick is earliest (current, velocity or position, in that order at a tie). */
static LoopClock earliest_loop(const ModelData *d) {
    LoopClock earliest = loop_clock(d, CLOCK_current_clock);
    const LoopClock others[] = {loop_clock(d, CLOCK_velocity_clock), loop_clock(d, CLOCK_position_clock)};
    for (size_t k = 0; k < sizeof others / sizeof others[0]; k++)
        if (others[k].next < earliest.next) earliest = others[k];
    return earliest;
}

/* The tick k an activation of `loop` at t runs: its next tick, and no tick of another loop before it
 * still to run. FMU_DISCARD with a log line otherwise (nothing changed). */
static FmuStatus activation_tick(const ModelInstance *m, LoopClock loop, double t, long long *k) {
    const ModelData *d = &m->data.model;
    const double Tc = m->data.r[VR_T_current];
    const double nearest = floor((t - d->t_start) / Tc + 0.5);
    const LoopClock earliest = earliest_loop(d);
    if (!(fabs(nearest) < 1e15) || !is_at_tick(m, t, tick_time(m, (long long)nearest)) ||
        (long long)nearest % loop.every != 0) {
        fmu_error(m, "fmi3ActivateModelPartition: t = %.17g s is no tick of the %s loop (every %.17g s from %.17g s)",
                  t, loop.name, (double)loop.every * Tc, d->t_start);
        return FMU_DISCARD;
    }
    *k = (long long)nearest;
    if (*k != loop.next) {
        fmu_error(m, "fmi3ActivateModelPartition: the %s loop's next tick is at t = %.17g s, not %.17g s (%s)",
                  loop.name, tick_time(m, loop.next), t, *k < loop.next ? "it ran already" : "ticks were left out");
        return FMU_DISCARD;
    }
    if (earliest.next < *k) {
        fmu_error(m, "fmi3ActivateModelPartition: the %s loop at t = %.17g s before the %s loop's tick at t = %.17g s",
                  loop.name, t, earliest.name, tick_time(m, earliest.next));
        return FMU_DISCARD;
    }
    return FMU_OK;
}

/* The inputs now set, taken at the first activation after they were set, at its time t. */
static void take_inputs(ModelInstance *m, double t) {
    ModelData *d = &m->data.model;
    take_sample_if_new(m, t);
    d->inputs_time = t;
    d->since_inputs = (Covered){0, 0.0, 0.0};
}

/* The current loop's tick k, then the winding over the period it starts. */
static void current_period(ModelInstance *m, long long k) {
    ModelData *d = &m->data.model;
    const double emf = back_emf(m);
    current_loop(m, k, emf);
    advance_period(m, emf, &d->since_inputs);
    write_outputs(m, d->since_inputs.charge / covered_seconds(m, &d->since_inputs));
}

FmuStatus model_activate_partition(ModelInstance *m, int clock, double t, int inputs_set) {
    const double *r = m->data.r;
    long long k;
    if (activation_tick(m, loop_clock(&m->data.model, clock), t, &k) != FMU_OK) return FMU_DISCARD;
    if (inputs_set) take_inputs(m, t);
    if (clock == CLOCK_position_clock)
        position_loop(m, k, r[VR_q_meas] + r[VR_dq_meas] * (t - m->data.model.inputs_time));
    else if (clock == CLOCK_velocity_clock) velocity_loop(m, k);
    else current_period(m, k);
    return FMU_OK;
}
#endif

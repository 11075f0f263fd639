/* The master's inner loop in C; see cosim_loop.h for what it does and who fills it in. */
#define _POSIX_C_SOURCE 199309L
#include "cosim_loop.h"

#include <math.h>
#include <string.h>
#include <time.h>

static double wall_seconds(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* A failed call: remember where, so the Python master can name instance, call, time and status. */
static int fail(CosimState *s, int status, int op, int instance, int64_t group, int64_t tick) {
    s->status = status;
    s->op = op;
    s->instance = instance;
    s->group = (int32_t)group;
    s->tick = tick;
    return status;
}

/* An FMI 3.0 get: the whole variables into the elements, then scalar j from element pick[j]
 * (only when the call succeeded, as cosim/fmi/fmi3.py's translation does). */
static int get_elements(const CosimTransfer *g) {
    const size_t n_vr = (size_t)g->n_vr, n_el = (size_t)g->n_elements;
    const int64_t *pick = g->pick;
    int status;
    if (g->kind == COSIM_REAL) {
        double *e = (double *)g->elements, *v = (double *)g->values;
        status = ((cosim_float64_fn)g->fn)(g->component, g->vr, n_vr, e, n_el);
        if (status <= 1)
            for (int64_t j = 0; j < g->n; j++) v[j] = e[pick[j]];
    } else if (g->kind == COSIM_INT) {
        int32_t *e = (int32_t *)g->elements;
        int *v = (int *)g->values;
        status = ((cosim_int32_fn)g->fn)(g->component, g->vr, n_vr, e, n_el);
        if (status <= 1)
            for (int64_t j = 0; j < g->n; j++) v[j] = e[pick[j]];
    } else {
        bool *e = (bool *)g->elements;
        int *v = (int *)g->values;
        status = ((cosim_bool_fn)g->fn)(g->component, g->vr, n_vr, e, n_el);
        if (status <= 1)
            for (int64_t j = 0; j < g->n; j++) v[j] = e[pick[j]];
    }
    return status;
}

/* An FMI 3.0 set of the scalars in g->values: each into its element, then every element handed
 * over (the others hold what was set before). */
static int set_elements(const CosimTransfer *g) {
    const size_t n_vr = (size_t)g->n_vr, n_el = (size_t)g->n_elements;
    const int64_t *pick = g->pick;
    if (g->kind == COSIM_REAL) {
        double *e = (double *)g->elements;
        const double *v = (const double *)g->values;
        for (int64_t j = 0; j < g->n; j++) e[pick[j]] = v[j];
        return ((cosim_float64_fn)g->fn)(g->component, g->vr, n_vr, e, n_el);
    } else if (g->kind == COSIM_INT) {
        int32_t *e = (int32_t *)g->elements;
        const int *v = (const int *)g->values;
        for (int64_t j = 0; j < g->n; j++) e[pick[j]] = v[j];
        return ((cosim_int32_fn)g->fn)(g->component, g->vr, n_vr, e, n_el);
    } else {
        bool *e = (bool *)g->elements;
        const int *v = (const int *)g->values;
        for (int64_t j = 0; j < g->n; j++) e[pick[j]] = v[j] != 0;
        return ((cosim_bool_fn)g->fn)(g->component, g->vr, n_vr, e, n_el);
    }
}

/* An FMI 2.0 get or set: fn(component, vr, n, values), the same signature both ways. */
static int call_fmi2(const CosimTransfer *g) {
    return g->kind == COSIM_REAL ? ((cosim_real_fn)g->fn)(g->component, g->vr, (size_t)g->n, (double *)g->values)
                                 : ((cosim_int_fn)g->fn)(g->component, g->vr, (size_t)g->n, (int *)g->values);
}

static int get_group(const CosimTransfer *g) { return g->convention == COSIM_FMI3 ? get_elements(g) : call_fmi2(g); }

/* The inputs in g->values handed to the FMU: one fmi2Set or fmi3Set call. */
static int put_inputs(const CosimTransfer *g) { return g->convention == COSIM_FMI3 ? set_elements(g) : call_fmi2(g); }

/* The gather of np.take(values, gather, out=dest) followed by one Set call. */
static int set_group(const CosimTransfer *g) {
    if (g->kind == COSIM_REAL) {
        const double *src = (const double *)g->source;
        double *dst = (double *)g->values;
        for (int64_t j = 0; j < g->n; j++) dst[j] = src[g->index[j]];
    } else {
        const int *src = (const int *)g->source;
        int *dst = (int *)g->values;
        for (int64_t j = 0; j < g->n; j++) dst[j] = src[g->index[j]];
    }
    return put_inputs(g);
}

/* fmi2DoStep, or fmi3DoStep (its event and early-return outputs unread: see cosim_do_step3_fn).
 * An FMI 3.0 FMU ending the simulation is said as FMI 2.0 says it, fmi2Discard, with `ended` and
 * the time in the state, so that the master tells it from a failed step. */
static int do_step(const CosimLoop *L, CosimState *s, int32_t i, double t, double h) {
    if (L->convention && L->convention[i] == COSIM_FMI3) {
        bool event_handling_needed, terminate = false, early_return;
        double last_successful_time = t + h;
        /* stored as cosim_do_step_fn; cast back to its own type through the generic one */
        const cosim_do_step3_fn step3 = (cosim_do_step3_fn)(void (*)(void))L->do_step[i];
        const int status = step3(L->components[i], t, h, true, &event_handling_needed, &terminate, &early_return,
                                 &last_successful_time);
        if (status <= 1 && terminate) {
            s->ended = 1;
            s->end_time = last_successful_time;
            return 2; /* fmi2Discard */
        }
        return status;
    }
    return L->do_step[i](L->components[i], t, h, 1);
}

/* Value slot `slot` of buffer position `idx`: the buffer itself for slot 0, else the history. */
static double slot_value(const CosimHistory *H, const double *values, int32_t slot, int64_t idx) {
    return slot == 0 ? values[idx] : H->history[(slot - 1) * H->n_real + idx];
}

/* A GET of instance i: when its outputs are for a later time than its newest ones, its Real
 * values move one slot down the history first (cosim/model/extrapolation.py). */
static void shift_history(const CosimLoop *L, int32_t i, int64_t tick) {
    CosimHistory *H = L->history;
    const int64_t t_out = tick + H->publish_delay[i];
    if (t_out <= H->last_publication[i]) return;
    H->last_publication[i] = t_out;
    for (int64_t g = L->get_start[i]; g < L->get_start[i + 1]; g++) {
        const CosimTransfer *x = &L->gets[g];
        if (x->kind != COSIM_REAL) continue;
        for (int64_t s = H->depth - 2; s >= 1; s--)
            memcpy(H->history + s * H->n_real + x->offset, H->history + (s - 1) * H->n_real + x->offset,
                   (size_t)x->n * sizeof(double));
        memcpy(H->history + x->offset, x->values, (size_t)x->n * sizeof(double));
    }
}

/* The extrapolated Real inputs of one SET group: y = a + (a - b) w1 [+ (b - c) w2], as
 * PythonLoop computes them with numpy, operation by operation. */
static void extrapolate(const CosimHistory *H, const CosimTransfer *g, const double *w) {
    const double *src = (const double *)g->source;
    double *dst = (double *)g->values;
    for (int64_t j = 0; j < g->n; j++) {
        const int64_t idx = g->index[j];
        const double a = src[idx], b = H->history[idx];
        double y = a + (a - b) * w[2 * j];
        if (H->order == 2) y = y + (b - H->history[H->n_real + idx]) * w[2 * j + 1];
        dst[j] = y;
    }
}

/* The coupling defect of each Real input of a SET group (cosim/model/extrapolation.py), accumulated. */
static void accumulate_defects(const CosimHistory *H, const CosimTransfer *g, const int32_t *slots, const double *e) {
    const double *src = (const double *)g->source;
    for (int64_t j = 0; j < g->n; j++) {
        const int32_t b = slots[2 * j], a = slots[2 * j + 1];
        const int64_t idx = g->index[j], in = g->offset + j;
        double pred, d;
        if (b < 0) continue;
        pred = slot_value(H, src, b, idx);
        if (H->order >= 1) {
            const double next = slot_value(H, src, b + 1, idx);
            const double p1 = pred + (pred - next) * e[2 * j];
            if (H->order == 2) pred = p1 + (next - slot_value(H, src, b + 2, idx)) * e[2 * j + 1];
            else pred = p1;
        }
        d = pred - slot_value(H, src, a, idx);
        if (fabs(d) > H->defect_max[in]) H->defect_max[in] = fabs(d);
        H->defect_sum_sq[in] += d * d;
        H->defect_count[in]++;
    }
}

/* The energy of instance i's last step across its power bonds, from the inputs it was given for
 * that step (before they are replaced), as PythonLoop._exchange_power computes it. */
static void exchange_power(const CosimLoop *L, int32_t i, int64_t tick) {
    const CosimHistory *H = L->history;
    const double *reals = NULL, *inputs = NULL;
    for (int64_t g = L->set_start[i]; g < L->set_start[i + 1]; g++)
        if (L->sets[g].kind == COSIM_REAL) inputs = (const double *)L->sets[g].values, reals = L->sets[g].source;
    if (!inputs) return;
    for (int64_t n = 0; n < H->n_bonds; n++) {
        const int64_t *x = H->bond_index + 6 * n;
        double *state = H->bond_state + 4 * n, residual;
        if (x[0] != i && x[1] != i) continue;
        if (x[0] == i && tick > 0) state[0] += (reals[x[2]] * inputs[x[3]]) * H->bond_step[2 * n];
        if (x[1] == i) {
            if (tick > 0) state[1] += (inputs[x[4]] * (0.5 * (state[2] + reals[x[5]]))) * H->bond_step[2 * n + 1];
            state[2] = reals[x[5]];
        }
        residual = state[0] - state[1];
        if (fabs(residual) > state[3]) state[3] = fabs(residual);
        if (tick / H->trace_every < H->trace_len) H->trace[n * H->trace_len + tick / H->trace_every] = residual;
    }
}

/* A SET of a Real group with a history: defects first (from the history as it is), then the
 * inputs, extrapolated or held, then the Set call. */
static int set_with_history(const CosimLoop *L, const CosimTransfer *g, int64_t o, int64_t level) {
    const CosimHistory *H = L->history;
    const int64_t slot = L->history->op_slot[o];
    const int64_t at = 2 * (level * H->slots + slot);
    if (g->kind != COSIM_REAL || slot < 0) return set_group(g);
    if (H->defects) accumulate_defects(H, g, H->defect_slots + at, H->defect_weights + at);
    if (H->order == 0) return set_group(g);
    extrapolate(H, g, H->weights + at);
    return put_inputs(g);
}

/* The sample at S->next_tick: each group read into its scratch array, then into its columns. */
static int sample_row(CosimSampler *S, CosimState *s, int64_t si) {
    double *row;
    if (S->filled >= S->capacity) return fail(s, 3, COSIM_SAMPLE, -1, -1, S->next_tick); /* no room: a caller's bug */
    row = S->rows + S->filled * S->columns;
    for (int64_t g = 0; g < S->n_groups; g++) {
        const CosimTransfer *r = &S->groups[g];
        const int status = get_group(r);
        if (status > 1) {
            s->sampler = (int32_t)si;
            return fail(s, status, COSIM_SAMPLE, r->instance, g, S->next_tick);
        }
        if (r->kind == COSIM_REAL)
            for (int64_t j = 0; j < r->n; j++) row[r->index[j]] = ((const double *)r->values)[j];
        else
            for (int64_t j = 0; j < r->n; j++) row[r->index[j]] = (double)((const int *)r->values)[j];
    }
    S->filled++;
    S->next_tick += S->interval_ticks;
    return 0;
}

/* Every sample due at or before `tick`; returns the failing status or 0. */
static int sample_until(const CosimLoop *L, CosimState *s, int64_t tick) {
    for (int64_t k = 0; k < L->n_samplers; k++) {
        CosimSampler *S = &L->samplers[k];
        while (S->next_tick <= tick && S->next_tick <= S->last_tick)
            if (sample_row(S, s, k)) return s->status;
    }
    return 0;
}

/* Whether every chunk can hold the samples due up to the end of the period starting at `base`. */
static int room_for_period(const CosimLoop *L, int64_t base) {
    const int64_t end = base + L->period < L->stop_ticks ? base + L->period : L->stop_ticks;
    for (int64_t k = 0; k < L->n_samplers; k++) {
        const CosimSampler *S = &L->samplers[k];
        const int64_t upto = end < S->last_tick ? end : S->last_tick;
        const int64_t need = S->next_tick <= upto ? (upto - S->next_tick) / S->interval_ticks + 1 : 0;
        if (S->filled + need > S->capacity) return 0;
    }
    return 1;
}

/* The ops at one tick; returns the failing status or 0. */
static int run_tick(const CosimLoop *L, CosimState *s, int64_t j, int64_t tick, int64_t level) {
    const double t = L->start_time + (double)tick * L->dt;
    for (int64_t o = L->op_start[j]; o < L->op_start[j + 1]; o++) {
        const int code = L->ops[2 * o], i = L->ops[2 * o + 1];
        int status = 0;
        switch (code) {
        case COSIM_STEP:
            status = do_step(L, s, i, t, (double)L->step_ticks[i] * L->dt);
            if (status > 1) return fail(s, status, code, i, -1, tick);
            break;
        case COSIM_SET:
            if (L->history && L->history->n_bonds) exchange_power(L, i, tick);
            for (int64_t g = L->set_start[i]; g < L->set_start[i + 1]; g++) {
                status = L->history ? set_with_history(L, &L->sets[g], o, level) : set_group(&L->sets[g]);
                if (status > 1) return fail(s, status, code, i, g, tick);
            }
            break;
        case COSIM_GET:
            if (L->history) shift_history(L, i, tick);
            for (int64_t g = L->get_start[i]; g < L->get_start[i + 1]; g++)
                if ((status = get_group(&L->gets[g])) > 1) return fail(s, status, code, i, g, tick);
            break;
        default: return fail(s, 3, code, i, -1, tick); /* a corrupt table: refuse rather than guess */
        }
    }
    return 0;
}

/* cosim_struct_layout's table (cosim_loop.h): one row per struct, then one per field in declaration order. */
#define LAYOUT_STRUCT(s) \
    { #s, NULL, 0, (int64_t)sizeof(s) }
#define LAYOUT_FIELD(s, f) \
    { #s, #f, (int64_t)offsetof(s, f), (int64_t)sizeof(((s *)0)->f) }
#define TRANSFER(f) LAYOUT_FIELD(CosimTransfer, f)
#define HISTORY(f)  LAYOUT_FIELD(CosimHistory, f)
#define SAMPLER(f)  LAYOUT_FIELD(CosimSampler, f)
#define LOOP(f)     LAYOUT_FIELD(CosimLoop, f)
#define STATE(f)    LAYOUT_FIELD(CosimState, f)

static const CosimFieldLayout LAYOUT[] = {
    LAYOUT_STRUCT(CosimTransfer),
    TRANSFER(fn),
    TRANSFER(component),
    TRANSFER(vr),
    TRANSFER(n),
    TRANSFER(kind),
    TRANSFER(instance),
    TRANSFER(values),
    TRANSFER(source),
    TRANSFER(index),
    TRANSFER(offset),
    TRANSFER(convention),
    TRANSFER(unused),
    TRANSFER(n_vr),
    TRANSFER(n_elements),
    TRANSFER(elements),
    TRANSFER(pick),
    LAYOUT_STRUCT(CosimHistory),
    HISTORY(order),
    HISTORY(defects),
    HISTORY(depth),
    HISTORY(n_real),
    HISTORY(history),
    HISTORY(last_publication),
    HISTORY(publish_delay),
    HISTORY(levels),
    HISTORY(slots),
    HISTORY(op_slot),
    HISTORY(weights),
    HISTORY(defect_weights),
    HISTORY(defect_slots),
    HISTORY(defect_max),
    HISTORY(defect_sum_sq),
    HISTORY(defect_count),
    HISTORY(n_bonds),
    HISTORY(trace_every),
    HISTORY(bond_index),
    HISTORY(bond_step),
    HISTORY(bond_state),
    HISTORY(trace),
    HISTORY(trace_len),
    LAYOUT_STRUCT(CosimSampler),
    SAMPLER(interval_ticks),
    SAMPLER(next_tick),
    SAMPLER(last_tick),
    SAMPLER(groups),
    SAMPLER(n_groups),
    SAMPLER(rows),
    SAMPLER(capacity),
    SAMPLER(columns),
    SAMPLER(filled),
    LAYOUT_STRUCT(CosimLoop),
    LOOP(dt),
    LOOP(stop_ticks),
    LOOP(period),
    LOOP(n_offsets),
    LOOP(offsets),
    LOOP(op_start),
    LOOP(ops),
    LOOP(n_instances),
    LOOP(components),
    LOOP(do_step),
    LOOP(convention),
    LOOP(step_ticks),
    LOOP(gets),
    LOOP(sets),
    LOOP(get_start),
    LOOP(set_start),
    LOOP(samplers),
    LOOP(n_samplers),
    LOOP(history),
    LOOP(start_time),
    LAYOUT_STRUCT(CosimState),
    STATE(tick),
    STATE(status),
    STATE(op),
    STATE(instance),
    STATE(group),
    STATE(sampler),
    STATE(ended),
    STATE(end_time),
};

const CosimFieldLayout *cosim_struct_layout(int64_t *count) {
    *count = (int64_t)(sizeof LAYOUT / sizeof LAYOUT[0]);
    return LAYOUT;
}

/* At the stop: the samples due up to it (the last at the stop time itself). */
static int64_t finish_run(const CosimLoop *L, CosimState *s, int64_t c_reached, int64_t c1) {
    s->tick = L->stop_ticks;
    return sample_until(L, s, L->stop_ticks) ? c_reached : c1;
}

int64_t cosim_run_periods(const CosimLoop *L, int64_t c0, int64_t c1, double max_wall, CosimState *s) {
    const double deadline = max_wall > 0.0 ? wall_seconds() + max_wall : 0.0;
    s->status = 0;
    s->op = -1;
    s->instance = -1;
    s->group = -1;
    s->sampler = -1;
    s->ended = 0;
    s->end_time = 0.0;
    for (int64_t c = c0; c < c1; c++) {
        const int64_t base = c * L->period;
        const int64_t level = L->history ? (c < L->history->levels ? c : L->history->levels - 1) : 0;
        if (c > c0 && ((max_wall > 0.0 && wall_seconds() >= deadline) || !room_for_period(L, base))) {
            s->tick = base;
            return c;
        }
        for (int64_t j = 0; j < L->n_offsets; j++) {
            const int64_t tick = base + L->offsets[j];
            if (tick >= L->stop_ticks) return finish_run(L, s, c, c1);
            if (sample_until(L, s, tick) || run_tick(L, s, j, tick, level)) return c;
        }
    }
    if (c1 * L->period >= L->stop_ticks) return finish_run(L, s, c1 - 1, c1);
    s->tick = c1 * L->period;
    return c1;
}

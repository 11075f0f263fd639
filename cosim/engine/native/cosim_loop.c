/* The master's inner loop in C; see cosim_loop.h for what it does and who fills it in. */
#define _POSIX_C_SOURCE 199309L
#include "cosim_loop.h"

#include <math.h>
#include <stdatomic.h>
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

/* Bytes of one value of a kind. */
static size_t kind_size(int32_t kind) {
    switch (kind) {
    case COSIM_REAL:
    case COSIM_INT64:
    case COSIM_UINT64: return 8;
    case COSIM_INT:
    case COSIM_BOOL:
    case COSIM_FLOAT32:
    case COSIM_UINT32: return 4;
    case COSIM_INT16:
    case COSIM_UINT16: return 2;
    default: return 1;
    }
}

/* Value j of an array of a kind, as a double (a float kind), or as int64_t / uint64_t. */
static int is_float(int32_t kind) { return kind == COSIM_REAL || kind == COSIM_FLOAT32; }
static double load_float(int32_t kind, const void *a, int64_t j) {
    return kind == COSIM_REAL ? ((const double *)a)[j] : (double)((const float *)a)[j];
}
static int64_t load_int(int32_t kind, const void *a, int64_t j) {
    switch (kind) {
    case COSIM_INT8: return ((const int8_t *)a)[j];
    case COSIM_UINT8: return ((const uint8_t *)a)[j];
    case COSIM_INT16: return ((const int16_t *)a)[j];
    case COSIM_UINT16: return ((const uint16_t *)a)[j];
    case COSIM_INT:
    case COSIM_BOOL: return ((const int32_t *)a)[j];
    case COSIM_UINT32: return ((const uint32_t *)a)[j];
    case COSIM_BOOL8: return ((const bool *)a)[j];
    default: return ((const int64_t *)a)[j]; /* COSIM_INT64; COSIM_UINT64 only ever into itself */
    }
}
static void store(int32_t kind, void *a, int64_t j, int64_t i, double x) {
    switch (kind) {
    case COSIM_REAL: ((double *)a)[j] = x; break;
    case COSIM_FLOAT32: ((float *)a)[j] = (float)x; break;
    case COSIM_INT8: ((int8_t *)a)[j] = (int8_t)i; break;
    case COSIM_UINT8: ((uint8_t *)a)[j] = (uint8_t)i; break;
    case COSIM_INT16: ((int16_t *)a)[j] = (int16_t)i; break;
    case COSIM_UINT16: ((uint16_t *)a)[j] = (uint16_t)i; break;
    case COSIM_INT:
    case COSIM_BOOL: ((int32_t *)a)[j] = (int32_t)i; break;
    case COSIM_UINT32: ((uint32_t *)a)[j] = (uint32_t)i; break;
    case COSIM_BOOL8: ((bool *)a)[j] = i != 0; break;
    default: ((int64_t *)a)[j] = i; break;
    }
}

/* to[to_at[j]] = from[from_at[j]] for j < n (an index NULL: j itself), of kinds to_kind and
 * from_kind: the bits themselves for one kind, else the value converted (exactly, for the
 * conversions the master makes; a Boolean's int32 as bool and back). */
#define MOVE_BITS(T) \
    for (int64_t j = 0; j < n; j++) ((T *)to)[to_at ? to_at[j] : j] = ((const T *)from)[from_at ? from_at[j] : j];
static void move(int32_t to_kind, void *to, const int64_t *to_at, int32_t from_kind, const void *from,
                 const int64_t *from_at, int64_t n) {
    if (to_kind == from_kind) { /* a group's few values: a loop costs less than a call of memcpy */
        switch (kind_size(to_kind)) {
        case 8: MOVE_BITS(uint64_t) break;
        case 4: MOVE_BITS(uint32_t) break;
        case 2: MOVE_BITS(uint16_t) break;
        default: MOVE_BITS(uint8_t) break;
        }
        return;
    }
    for (int64_t j = 0; j < n; j++) {
        const int64_t s = from_at ? from_at[j] : j, t = to_at ? to_at[j] : j;
        if (is_float(from_kind)) store(to_kind, to, t, 0, load_float(from_kind, from, s));
        else {
            const int64_t i = load_int(from_kind, from, s);
            store(to_kind, to, t, i, (double)i);
        }
    }
}

/* One FMI 3.0 call on the whole variables, their elements in `e`, of a type other than Float64:
 * fmi3Get<type> or fmi3Set<type>, the type its elements'. */
static int call_other_elements(const CosimTransfer *g, void *e) {
    void *c = g->component;
    const unsigned *vr = g->vr;
    const size_t n_vr = (size_t)g->n_vr, n_el = (size_t)g->n_elements;
    switch (g->element_kind) {
    case COSIM_FLOAT32: return ((cosim_float32_fn)g->fn)(c, vr, n_vr, (float *)e, n_el);
    case COSIM_INT8: return ((cosim_int8_fn)g->fn)(c, vr, n_vr, (int8_t *)e, n_el);
    case COSIM_UINT8: return ((cosim_uint8_fn)g->fn)(c, vr, n_vr, (uint8_t *)e, n_el);
    case COSIM_INT16: return ((cosim_int16_fn)g->fn)(c, vr, n_vr, (int16_t *)e, n_el);
    case COSIM_UINT16: return ((cosim_uint16_fn)g->fn)(c, vr, n_vr, (uint16_t *)e, n_el);
    case COSIM_INT: return ((cosim_int32_fn)g->fn)(c, vr, n_vr, (int32_t *)e, n_el);
    case COSIM_UINT32: return ((cosim_uint32_fn)g->fn)(c, vr, n_vr, (uint32_t *)e, n_el);
    case COSIM_INT64: return ((cosim_int64_fn)g->fn)(c, vr, n_vr, (int64_t *)e, n_el);
    case COSIM_UINT64: return ((cosim_uint64_fn)g->fn)(c, vr, n_vr, (uint64_t *)e, n_el);
    case COSIM_BOOL8: return ((cosim_bool_fn)g->fn)(c, vr, n_vr, (bool *)e, n_el);
    default: return 3; /* a kind no FMU function takes: a table's bug, refused */
    }
}

/* One FMI 3.0 call on the whole variables, their elements in `e`: a Float64 one (most are) here,
 * where it is inlined, the others through the switch. */
static inline int call_elements(const CosimTransfer *g, void *e) {
    if (g->element_kind != COSIM_REAL) return call_other_elements(g, e);
    return ((cosim_float64_fn)g->fn)(g->component, g->vr, (size_t)g->n_vr, (double *)e, (size_t)g->n_elements);
}

/* An FMI 2.0 get or set of the scalars of a kind (Real, or Integer and Boolean as int) in `values`. */
static int call_fmi2(const CosimTransfer *g, int32_t kind, void *values) {
    return kind == COSIM_REAL ? ((cosim_real_fn)g->fn)(g->component, g->vr, (size_t)g->n, (double *)values)
                              : ((cosim_int_fn)g->fn)(g->component, g->vr, (size_t)g->n, (int *)values);
}

static int call_python(const CosimTransfer *g, int64_t row) {
    /* stored as void *; cast back to its own type through a function pointer type */
    return ((cosim_callback_fn)(void (*)(void))g->fn)(row);
}

/* A get: straight into the values (FMI 2.0; FMI 3.0 when its elements are the scalars themselves,
 * in order and of the values' kind), or into the elements (FMI 3.0's whole variables, a converting
 * get's scratch) and then scalar j from element pick[j], only when the call succeeded (as
 * cosim/fmi/fmi3.py's translation does; a failed get ends the run either way). */
static int get_group(const CosimTransfer *g) {
    int status;
    if (g->kind == COSIM_CALLBACK) return call_python(g, -1);
    if (!g->elements)
        return g->convention == COSIM_FMI3 ? call_elements(g, g->values) : call_fmi2(g, g->kind, g->values);
    status = g->convention == COSIM_FMI3 ? call_elements(g, g->elements) : call_fmi2(g, g->element_kind, g->elements);
    if (status <= 1) move(g->kind, g->values, NULL, g->element_kind, g->elements, g->pick, g->n);
    return status;
}

/* The inputs whose units convert (cosim/model/units.py), in place: x * scale + shift in double (two
 * roundings: no fused multiply-add, see CMakeLists.txt), a Float32 input rounded once when stored,
 * as numpy computes them in SetGroup.convert_units. */
static void convert_units(const CosimTransfer *g) {
    for (int64_t k = 0; k < g->n_convert; k++) {
        const int64_t j = g->convert_at[k];
        if (g->kind == COSIM_FLOAT32) {
            float *v = (float *)g->values;
            v[j] = (float)((double)v[j] * g->scale[k] + g->shift[k]);
        } else {
            double *v = (double *)g->values;
            v[j] = v[j] * g->scale[k] + g->shift[k];
        }
    }
}

/* The inputs in g->values handed to the FMU (converted first where their units differ): one fmi2Set
 * call, or for FMI 3.0 each into its element and every element handed over (the others hold what
 * was set before). */
static int put_inputs(const CosimTransfer *g) {
    if (g->n_convert) convert_units(g);
    if (g->convention != COSIM_FMI3) return call_fmi2(g, g->kind, g->values);
    move(g->element_kind, g->elements, g->pick, g->kind, g->values, NULL, g->n);
    return call_elements(g, g->elements);
}

/* An FMI 3.0 set whose elements are its Real scalars, in order, without unit conversion: the
 * gather can fill both at once. */
static int elements_are_real_inputs(const CosimTransfer *g) {
    return g->convention == COSIM_FMI3 && !g->pick && g->element_kind == COSIM_REAL && !g->n_convert;
}

/* The gather of np.take(values, gather, out=dest) followed by one Set call. */
static int set_group(const CosimTransfer *g) {
    if (g->kind == COSIM_REAL) { /* the common case, without the call */
        const double *src = (const double *)g->source;
        double *dst = (double *)g->values;
        if (elements_are_real_inputs(g)) {
            double *elements = (double *)g->elements;
            for (int64_t j = 0; j < g->n; j++) elements[j] = dst[j] = src[g->index[j]];
            return call_elements(g, elements);
        }
        for (int64_t j = 0; j < g->n; j++) dst[j] = src[g->index[j]];
    } else if (g->kind == COSIM_CALLBACK) return call_python(g, -1);
    else move(g->kind, g->values, NULL, g->kind, g->source, g->index, g->n);
    return put_inputs(g);
}

/* The inputs of a file at tick k (CosimInputTable: the row by binary search, then each value held
 * or interpolated, as cosim/engine/file_inputs.py computes it) and their Set call. */
static int set_from_table(const CosimInputTable *x, int64_t tick) {
    const double k = (double)tick;
    const int64_t n = x->set.n;
    int64_t lo = 0, hi = x->n_rows; /* lo: the first row after k */
    while (lo < hi) {
        const int64_t mid = lo + (hi - lo) / 2;
        if (x->ticks[mid] <= k) lo = mid + 1;
        else hi = mid;
    }
    for (int64_t j = 0; j < n; j++) {
        const int64_t row = lo > 0 ? lo - 1 : 0;
        double y = x->table[row * n + j];
        if (lo > 0 && lo < x->n_rows && x->interpolate[j]) {
            const double x0 = x->ticks[row], x1 = x->ticks[lo];
            y = y + (x->table[lo * n + j] - y) * ((k - x0) / (x1 - x0));
        }
        store(x->set.kind, x->set.values, j, (int64_t)y, y);
    }
    return put_inputs(&x->set);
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
    for (int64_t k = H->bond_start[i]; k < H->bond_start[i + 1]; k++) { /* its own: a large system has many */
        const int64_t n = H->bond_list[k];
        const int64_t *x = H->bond_index + 6 * n;
        double *state = H->bond_state + 4 * n, residual;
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

/* Value j of a group's values (its kind) into `row` at byte offset `at`, as a field of `row_kind`. */
static void put_field(unsigned char *row, int64_t at, int32_t row_kind, int32_t kind, const void *values, int64_t j) {
    if (row_kind == kind)
        memcpy(row + at, (const unsigned char *)values + (size_t)j * kind_size(kind), kind_size(kind));
    else {
        unsigned char field[8]; /* the field built aligned, then copied (a packed row's fields are not) */
        move(row_kind, field, NULL, kind, values, &j, 1);
        memcpy(row + at, field, kind_size(row_kind));
    }
}

/* Sampler si's group g into row `filled` of its chunk (next_tick: the row's tick, for a failure). */
static int sample_group(const CosimSampler *S, CosimState *s, int64_t si, int64_t g, int64_t filled,
                        int64_t next_tick) {
    const CosimTransfer *r = &S->groups[g];
    unsigned char *row = S->rows + filled * S->row_bytes;
    s->running_op = -2 - si, s->running_group = g; /* for a crash's report (cosim/engine/isolated_run.py) */
    const int status = r->kind == COSIM_CALLBACK ? call_python(r, filled) : get_group(r);
    if (status > 1) {
        s->sampler = (int32_t)si;
        return fail(s, status, COSIM_SAMPLE, r->instance, g, next_tick);
    }
    if (r->kind == COSIM_CALLBACK) return 0;
    if (r->kind == COSIM_REAL && r->offset == COSIM_REAL) /* the common case, without a call per value */
        for (int64_t j = 0; j < r->n; j++) memcpy(row + r->index[j], (const double *)r->values + j, sizeof(double));
    else
        for (int64_t j = 0; j < r->n; j++) put_field(row, r->index[j], (int32_t)r->offset, r->kind, r->values, j);
    return 0;
}

/* Every sample of sampler si due at or before `tick` from the cursor (next_tick, filled), the
 * groups picked[0 .. n_picked) of it (picked NULL: all of them); returns the failing status or 0. */
static int sample_cursor(const CosimSampler *S, CosimState *s, int64_t si, int64_t *cursor, const int64_t *picked,
                         int64_t n_picked, int64_t tick) {
    while (cursor[0] <= tick && cursor[0] <= S->last_tick) {
        if (cursor[1] >= S->capacity) return fail(s, 3, COSIM_SAMPLE, -1, -1, cursor[0]); /* no room: a caller's bug */
        for (int64_t k = 0; k < (picked ? n_picked : S->n_groups); k++)
            if (sample_group(S, s, si, picked ? picked[k] : k, cursor[1], cursor[0])) return s->status;
        cursor[1]++;
        cursor[0] += S->interval_ticks;
    }
    return 0;
}

/* Every sample due at or before `tick`; returns the failing status or 0. */
static int sample_until(const CosimLoop *L, CosimState *s, int64_t tick) {
    for (int64_t k = 0; k < L->n_samplers; k++) {
        CosimSampler *S = &L->samplers[k];
        int64_t cursor[2] = {S->next_tick, S->filled};
        const int status = sample_cursor(S, s, k, cursor, NULL, 0, tick);
        S->next_tick = cursor[0];
        S->filled = cursor[1];
        if (status) return status;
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

/* Op o of the table at tick `tick` (time t); returns the failing status or 0. The one step of an
 * instance, whether the tick runs serially or its independent tasks run on the pool. */
static int run_op(const CosimLoop *L, CosimState *s, int64_t o, int64_t tick, double t, int64_t level) {
    const int code = L->ops[2 * o], i = L->ops[2 * o + 1];
    int status = 0;
    s->running_op = o, s->running_group = -1;
    switch (code) {
    case COSIM_STEP:
        status = do_step(L, s, i, t, (double)L->step_ticks[i] * L->dt);
        if (status > 1) return fail(s, status, code, i, -1, tick);
        break;
    case COSIM_SET:
        if (L->history && L->history->n_bonds) exchange_power(L, i, tick);
        for (int64_t g = L->set_start[i]; g < L->set_start[i + 1]; g++) {
            s->running_group = g;
            status = L->history ? set_with_history(L, &L->sets[g], o, level) : set_group(&L->sets[g]);
            if (status > 1) return fail(s, status, code, i, g, tick);
        }
        if (L->input_tables)
            for (int64_t g = L->input_start[i]; g < L->input_start[i + 1]; g++) {
                s->running_group = L->set_start[L->n_instances] + g;
                if ((status = set_from_table(&L->input_tables[g], tick)) > 1)
                    return fail(s, status, COSIM_SET_FROM_FILE, i, g, tick);
            }
        break;
    case COSIM_GET:
        if (L->history) shift_history(L, i, tick);
        for (int64_t g = L->get_start[i]; g < L->get_start[i + 1]; g++)
            if ((s->running_group = g, status = get_group(&L->gets[g])) > 1) return fail(s, status, code, i, g, tick);
        break;
    default: return fail(s, 3, code, i, -1, tick); /* a corrupt table: refuse rather than guess */
    }
    return 0;
}

/* One tick of the parallel loop: what each worker runs (cosim_pool_job_fn). */
typedef struct {
    const CosimLoop *L;
    int64_t j, tick, level;
    double t;
} TickJob;

/* Worker w's tasks at the tick, each to its end or its first failure (tasks are independent). A
 * task writes its state and failed_op only when it fails (the first failure ends the compiled run),
 * so that workers share no cache line on the way. */
static void run_worker_tasks(void *arg, int32_t w) {
    const TickJob *job = arg;
    const CosimLoop *L = job->L;
    const CosimParallel *P = L->parallel;
    for (int64_t k = P->task_start[job->j]; k < P->task_start[job->j + 1]; k++) {
        if (P->task_worker[k] != w) continue;
        for (int64_t x = P->task_op_start[k]; x < P->task_op_start[k + 1]; x++)
            if (run_op(L, &P->task_state[k], P->task_ops[x], job->tick, job->t, job->level)) {
                P->failed_op[k] = P->task_ops[x];
                break;
            }
    }
}

/* The ops at one tick; returns the failing status or 0. An offset of independent tasks runs them on
 * the pool and reports the failure of the lowest op index, the one the serial loop meets first. */
static int run_tick(const CosimLoop *L, CosimState *s, int64_t j, int64_t tick, int64_t level) {
    const double t = L->start_time + (double)tick * L->dt;
    const CosimParallel *P = L->parallel;
    if (P && P->parallel_offset[j]) {
        const TickJob job = {L, j, tick, level, t};
        int64_t first = -1;
        for (int64_t k = P->task_start[j]; k < P->task_start[j + 1]; k++) P->failed_op[k] = -1;
        s->running_op = COSIM_RUNNING_POOL, s->running_group = j;
        cosim_pool_run(P->pool, run_worker_tasks, (void *)&job);
        for (int64_t k = P->task_start[j]; k < P->task_start[j + 1]; k++)
            if (P->failed_op[k] >= 0 && (first < 0 || P->failed_op[k] < P->failed_op[first])) first = k;
        if (first < 0) return 0;
        *s = P->task_state[first];
        return s->status;
    }
    for (int64_t o = L->op_start[j]; o < L->op_start[j + 1]; o++)
        if (run_op(L, s, o, tick, t, level)) return s->status;
    return 0;
}

/* ------------------------------------------------------------------------------------ the groups */
/* The rows of sampler S due from its tick next_tick up to `tick` (at most its last). */
static int64_t rows_due(const CosimSampler *S, int64_t next_tick, int64_t tick) {
    const int64_t upto = tick < S->last_tick ? tick : S->last_tick;
    return next_tick <= upto ? (upto - next_tick) / S->interval_ticks + 1 : 0;
}

/* A group's position and whether it is still running are read by the other workers looking for
 * work while its worker writes them: atomically (relaxed; the group itself is handed over by
 * `claimed`, acquired and released). */
static int group_active(const CosimGroupRun *R) {
    return !__atomic_load_n(&R->done, __ATOMIC_RELAXED) && !__atomic_load_n(&R->failed, __ATOMIC_RELAXED);
}

static int64_t group_position(const CosimGroupRun *R) { return __atomic_load_n(&R->period, __ATOMIC_RELAXED); }

static void group_failed(CosimGroupRun *R, int64_t tick, int64_t op) {
    R->failed_at = tick;
    R->failed_op = op;
    __atomic_store_n(&R->failed, 1, __ATOMIC_RELAXED);
}

/* Group g's samples due at or before `tick`, each sampler from the group's own cursor. */
static int group_samples(const CosimLoop *L, int64_t g, CosimGroupRun *R, int64_t tick) {
    const CosimGroups *G = L->groups;
    for (int64_t k = 0; k < L->n_samplers; k++) {
        const int64_t at = G->sample_start[g * L->n_samplers + k], n = G->sample_start[g * L->n_samplers + k + 1] - at;
        if (sample_cursor(&L->samplers[k], &R->state, k, R->cursor + 2 * k, G->samples + at, n, tick)) {
            group_failed(R, tick, -1);
            return 1;
        }
    }
    return 0;
}

/* At the groups' stop tick: the group's samples due up to it, and it is done. */
static void group_finish(const CosimLoop *L, int64_t g, CosimGroupRun *R) {
    if (!group_samples(L, g, R, L->groups->stop_tick)) __atomic_store_n(&R->done, 1, __ATOMIC_RELAXED);
}

/* Period c of group g: at each offset its samples due, then its ops (from resume_op at the tick it
 * resumes at, its samples there taken before it stopped); the steps and sets of an instance that
 * ended the simulation are skipped (PythonLoop.run_after_end). Stops at its first failure. */
static void group_period(const CosimLoop *L, int64_t g, CosimGroupRun *R, int64_t c) {
    const CosimGroups *G = L->groups;
    const int64_t base = c * L->period;
    const int64_t level = L->history ? (c < L->history->levels ? c : L->history->levels - 1) : 0;
    for (int64_t j = 0; j < L->n_offsets; j++) {
        const int64_t tick = base + L->offsets[j], resuming = tick == R->resume_tick;
        const int64_t *from = G->ops + G->op_start[g * L->n_offsets + j],
                      *to = G->ops + G->op_start[g * L->n_offsets + j + 1];
        const double t = L->start_time + (double)tick * L->dt;
        if (tick < R->resume_tick) continue;
        if (tick >= G->stop_tick) {
            group_finish(L, g, R);
            return;
        }
        if (!resuming && group_samples(L, g, R, tick)) return;
        R->state.tick = tick; /* the tick being run, for crash_rows.c's handler */
        for (const int64_t *x = from; x < to; x++) {
            const int32_t code = L->ops[2 * *x], i = L->ops[2 * *x + 1];
            if ((resuming && *x < R->resume_op) || (G->ended && G->ended[i] && code != COSIM_GET)) continue;
            if (run_op(L, &R->state, *x, tick, t, level)) {
                group_failed(R, tick, *x);
                return;
            }
        }
        if (resuming) R->resume_tick = -1;
    }
    __atomic_store_n(&R->period, c + 1, __ATOMIC_RELAXED);
    if ((c + 1) * L->period >= G->stop_tick) group_finish(L, g, R);
}

/* One wake-up of the pool: the groups through the periods before `target`, SLICE_PERIODS at a time,
 * each slice by whichever worker is free (a group called through Python by the caller's alone),
 * the group furthest behind first: a worker that gets less of its core than the others (a
 * machine other processes share) takes fewer slices, and all end together. A group is run by one
 * worker at a time: the one whose claim took it. Ends for a worker when nothing is left it could
 * take, or at a slice's end once the wall time is up (the caller's worker asks every worker). */
enum { SLICE_PERIODS = 8 };

typedef struct {
    const CosimLoop *L;
    int64_t target;
    double deadline; /* 0: none */
    atomic_int stop; /* asked: each worker stops at the end of its slice */
} GroupJob;

/* The group worker w should run next and has claimed, or -1: none left that it could take. */
static int64_t claim_group(const GroupJob *job, int32_t w) {
    const CosimGroups *G = job->L->groups;
    for (;;) {
        int64_t best = -1, best_at = job->target;
        for (int64_t g = 0; g < G->n_groups; g++) {
            const CosimGroupRun *R = &G->runs[g];
            const int64_t at = group_position(R);
            if ((G->group_worker[g] >= 0 && G->group_worker[g] != w) || !group_active(R) || at >= best_at ||
                __atomic_load_n(&R->claimed, __ATOMIC_RELAXED))
                continue;
            best = g, best_at = at;
        }
        if (best < 0) return -1;
        int32_t free_ = 0;
        if (__atomic_compare_exchange_n(&G->runs[best].claimed, &free_, 1, 0, __ATOMIC_ACQUIRE, __ATOMIC_RELAXED))
            return best;
    }
}

static void run_worker_groups(void *arg, int32_t w) {
    GroupJob *job = arg;
    const CosimLoop *L = job->L;
    CosimGroupRun *runs = L->groups->runs;
    const int64_t thread = cosim_thread_id();
    for (int64_t ran = 0;; ran++) {
        int64_t g;
        if (ran > 0 && atomic_load_explicit(&job->stop, memory_order_relaxed)) return;
        if (ran > 0 && w == 0 && job->deadline > 0.0 && wall_seconds() >= job->deadline) {
            atomic_store_explicit(&job->stop, 1, memory_order_relaxed);
            return;
        }
        if ((g = claim_group(job, w)) < 0) return;
        runs[g].thread = thread;
        for (int k = 0; k < SLICE_PERIODS && group_active(&runs[g]) && runs[g].period < job->target; k++)
            group_period(L, g, &runs[g], runs[g].period);
        runs[g].thread = 0;
        __atomic_store_n(&runs[g].claimed, 0, __ATOMIC_RELEASE);
    }
}

/* The periods before `target` on the pool (one wake-up), without the wall-time limit when deadline is 0. */
static void run_groups_to(const CosimLoop *L, int64_t target, double deadline) {
    GroupJob job = {L, target, deadline, 0};
    cosim_pool_run(L->groups->pool, run_worker_groups, &job);
}

/* Whether the key a (of a failure: tick, samples 0 or ops 1, then their order) comes before b. */
static int key_before(const int64_t *a, const int64_t *b) {
    for (int k = 0; k < 4; k++)
        if (a[k] != b[k]) return a[k] < b[k];
    return 0;
}

/* The group whose failure the serial loop meets first: the lowest tick, at a tick the samples (by
 * sampler, then group) before the ops (by index); -1: none. A failure after the stop tick is not
 * met (the groups ran on past an FMU's end); a sample due by then is met there. */
static int64_t serial_first(const CosimLoop *L) {
    const CosimGroups *G = L->groups;
    int64_t first = -1, best[4] = {0};
    for (int64_t g = 0; g < G->n_groups; g++) {
        const CosimGroupRun *R = &G->runs[g];
        int64_t key[4];
        if (!R->failed || (R->failed_op >= 0 ? R->failed_at >= G->stop_tick : R->state.tick > G->stop_tick)) continue;
        key[0] = R->failed_at < G->stop_tick ? R->failed_at : G->stop_tick;
        key[1] = R->failed_op >= 0;
        key[2] = R->failed_op >= 0 ? R->failed_op : R->state.sampler;
        key[3] = R->failed_op >= 0 ? 0 : R->state.group;
        if (first < 0 || key_before(key, best)) {
            first = g;
            memcpy(best, key, sizeof key);
        }
    }
    return first;
}

/* Whether every chunk can hold the samples due up to the end of period c, counted from the
 * cursors the call started with (cursor: any group's, all move alike). */
static int room_from(const CosimLoop *L, const int64_t *cursor, int64_t c) {
    const int64_t end = (c + 1) * L->period < L->stop_ticks ? (c + 1) * L->period : L->stop_ticks;
    for (int64_t k = 0; k < L->n_samplers; k++) {
        const CosimSampler *S = &L->samplers[k];
        if (cursor[2 * k + 1] + rows_due(S, cursor[2 * k], end) > S->capacity) return 0;
    }
    return 1;
}

/* The cursor of a group that has (a failure: had, when it failed) taken the rows the serial loop
 * has, as the sampler's; the rows it took after the stop tick (it ran on past an FMU's end) not
 * counted. */
static void take_cursor(CosimSampler *S, const int64_t *cursor, int64_t stop_tick) {
    const int64_t after = cursor[0] > stop_tick + 1 ? (cursor[0] - stop_tick - 1) / S->interval_ticks : 0;
    S->next_tick = cursor[0] - after * S->interval_ticks;
    S->filled = cursor[1] - after;
}

/* cosim_run_periods with groups: each group from where it is (at c0, or where the last call left
 * it) up to the first period the chunks have no room for or c1, on the pool, with one wake-up
 * (and one more when the wall time stopped the workers at different periods, or a failure left
 * groups short of its tick: they then run on to the furthest, so that every group has passed a
 * failure before the first one is chosen). The rows are then the serial loop's: those of the
 * periods run, or at a failure those the serial loop had taken when it met it. */
static int64_t run_groups(const CosimLoop *L, int64_t c0, int64_t c1, double max_wall, CosimState *s) {
    const CosimGroups *G = L->groups;
    const double deadline = max_wall > 0.0 ? wall_seconds() + max_wall : 0.0;
    int64_t target = c1, first, furthest, agreed = 0;
    int all_done = 1;
    for (int64_t g = 0; g < G->n_groups && !G->keep_positions; g++) {
        CosimGroupRun *R = &G->runs[g];
        R->period = c0, R->resume_tick = -1, R->done = R->failed = 0;
        for (int64_t k = 0; k < L->n_samplers; k++)
            R->cursor[2 * k] = L->samplers[k].next_tick, R->cursor[2 * k + 1] = L->samplers[k].filled;
    }
    for (int64_t g = 0; g < G->n_groups; g++) /* past the stop already (an FMU ended the run before it) */
        if (group_active(&G->runs[g]) && G->runs[g].period * L->period >= G->stop_tick) group_finish(L, g, &G->runs[g]);
    for (int64_t c = c0 + 1; c < c1; c++)
        if (!room_from(L, G->runs[0].cursor, c)) {
            target = c;
            break;
        }
    s->running_op = COSIM_RUNNING_GROUPS, s->running_group = -1; /* for a crash's report */
    run_groups_to(L, target, deadline);
    for (;;) { /* every group on to the furthest one (a failure: past its tick) */
        int behind = 0;
        furthest = 0;
        for (int64_t g = 0; g < G->n_groups; g++) {
            const CosimGroupRun *R = &G->runs[g];
            const int64_t at = R->done ? target : R->failed ? R->failed_at / L->period + 1 : R->period;
            furthest = at > furthest ? at : furthest;
        }
        furthest = furthest < target ? furthest : target;
        for (int64_t g = 0; g < G->n_groups; g++) behind |= group_active(&G->runs[g]) && G->runs[g].period < furthest;
        if (!behind) break;
        run_groups_to(L, furthest, 0.0);
    }
    first = serial_first(L);
    for (int64_t g = 0; g < G->n_groups; g++) {
        const CosimGroupRun *R = &G->runs[g];
        all_done &= R->done || (R->failed && first < 0); /* a failure past an FMU's end is not met */
        if (!R->failed) agreed = g;
    }
    for (int64_t k = 0; k < L->n_samplers; k++) /* the rows complete: up to the first failure, or all */
        take_cursor(&L->samplers[k], G->runs[first >= 0 ? first : agreed].cursor + 2 * k, G->stop_tick);
    if (first >= 0) {
        *s = G->runs[first].state;
        return G->runs[first].failed_at / L->period;
    }
    if (all_done) {
        s->tick = G->stop_tick;
        return c1;
    }
    s->tick = furthest * L->period;
    return furthest;
}

/* cosim_struct_layout's table (cosim_loop.h): one row per struct, then one per field in declaration order. */
#define LAYOUT_STRUCT(s) \
    { #s, NULL, 0, (int64_t)sizeof(s) }
#define LAYOUT_FIELD(s, f) \
    { #s, #f, (int64_t)offsetof(s, f), (int64_t)sizeof(((s *)0)->f) }
#define TRANSFER(f)  LAYOUT_FIELD(CosimTransfer, f)
#define HISTORY(f)   LAYOUT_FIELD(CosimHistory, f)
#define SAMPLER(f)   LAYOUT_FIELD(CosimSampler, f)
#define INPUTS(f)    LAYOUT_FIELD(CosimInputTable, f)
#define LOOP(f)      LAYOUT_FIELD(CosimLoop, f)
#define STATE(f)     LAYOUT_FIELD(CosimState, f)
#define PARALLEL(f)  LAYOUT_FIELD(CosimParallel, f)
#define GROUP_RUN(f) LAYOUT_FIELD(CosimGroupRun, f)
#define GROUPS(f)    LAYOUT_FIELD(CosimGroups, f)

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
    TRANSFER(element_kind),
    TRANSFER(n_vr),
    TRANSFER(n_elements),
    TRANSFER(elements),
    TRANSFER(pick),
    TRANSFER(n_convert),
    TRANSFER(convert_at),
    TRANSFER(scale),
    TRANSFER(shift),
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
    HISTORY(bond_start),
    HISTORY(bond_list),
    LAYOUT_STRUCT(CosimSampler),
    SAMPLER(interval_ticks),
    SAMPLER(next_tick),
    SAMPLER(last_tick),
    SAMPLER(groups),
    SAMPLER(n_groups),
    SAMPLER(rows),
    SAMPLER(capacity),
    SAMPLER(row_bytes),
    SAMPLER(filled),
    LAYOUT_STRUCT(CosimInputTable),
    INPUTS(set),
    INPUTS(n_rows),
    INPUTS(ticks),
    INPUTS(table),
    INPUTS(interpolate),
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
    LOOP(input_tables),
    LOOP(input_start),
    LOOP(parallel),
    LOOP(groups),
    LAYOUT_STRUCT(CosimParallel),
    PARALLEL(pool),
    PARALLEL(task_start),
    PARALLEL(task_op_start),
    PARALLEL(task_ops),
    PARALLEL(task_worker),
    PARALLEL(parallel_offset),
    PARALLEL(task_state),
    PARALLEL(failed_op),
    LAYOUT_STRUCT(CosimGroupRun),
    GROUP_RUN(period),
    GROUP_RUN(resume_tick),
    GROUP_RUN(resume_op),
    GROUP_RUN(cursor),
    GROUP_RUN(done),
    GROUP_RUN(failed),
    GROUP_RUN(failed_at),
    GROUP_RUN(failed_op),
    GROUP_RUN(state),
    GROUP_RUN(claimed),
    GROUP_RUN(thread),
    GROUP_RUN(pad),
    LAYOUT_STRUCT(CosimGroups),
    GROUPS(pool),
    GROUPS(n_groups),
    GROUPS(group_worker),
    GROUPS(op_start),
    GROUPS(ops),
    GROUPS(sample_start),
    GROUPS(samples),
    GROUPS(runs),
    GROUPS(ended),
    GROUPS(stop_tick),
    GROUPS(keep_positions),
    LAYOUT_STRUCT(CosimState),
    STATE(tick),
    STATE(status),
    STATE(op),
    STATE(instance),
    STATE(group),
    STATE(sampler),
    STATE(ended),
    STATE(end_time),
    STATE(running_op),
    STATE(running_group),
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
    if (L->groups) return run_groups(L, c0, c1, max_wall, s);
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
            s->tick = tick; /* the tick being run, for crash_rows.c's handler */
            if (sample_until(L, s, tick) || run_tick(L, s, j, tick, level)) return c;
        }
    }
    if (c1 * L->period >= L->stop_ticks) return finish_run(L, s, c1 - 1, c1);
    s->tick = c1 * L->period;
    return c1;
}

/* The master's inner loop in C; see cosim_loop.h for what it does and who fills it in. */
#define _POSIX_C_SOURCE 199309L
#include "cosim_loop.h"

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

static int get_group(const CosimTransfer *g) {
    return g->kind == COSIM_REAL ? ((cosim_real_fn)g->fn)(g->component, g->vr, (size_t)g->n, (double *)g->values)
                                 : ((cosim_int_fn)g->fn)(g->component, g->vr, (size_t)g->n, (int *)g->values);
}

/* The gather of np.take(values, gather, out=dest) followed by one fmi2Set call. */
static int set_group(const CosimTransfer *g) {
    if (g->kind == COSIM_REAL) {
        const double *src = (const double *)g->source;
        double *dst = (double *)g->values;
        for (int64_t j = 0; j < g->n; j++) dst[j] = src[g->index[j]];
        return ((cosim_real_fn)g->fn)(g->component, g->vr, (size_t)g->n, dst);
    } else {
        const int *src = (const int *)g->source;
        int *dst = (int *)g->values;
        for (int64_t j = 0; j < g->n; j++) dst[j] = src[g->index[j]];
        return ((cosim_int_fn)g->fn)(g->component, g->vr, (size_t)g->n, dst);
    }
}

/* One row of the recorder: each group read into the scratch array, then into its columns. */
static int record_row(const CosimLoop *L, CosimState *s, int64_t tick) {
    double *row;
    if (s->rows >= L->record_rows) return 0;
    row = L->record_data + s->rows * L->record_columns;
    for (int64_t g = 0; g < L->n_records; g++) {
        const CosimTransfer *r = &L->records[g];
        CosimTransfer tmp = *r;
        int status;
        tmp.values = L->record_scratch;
        status = get_group(&tmp);
        if (status > 1) return fail(s, status, COSIM_RECORD, r->instance, g, tick);
        if (r->kind == COSIM_REAL)
            for (int64_t j = 0; j < r->n; j++) row[r->index[j]] = ((const double *)L->record_scratch)[j];
        else
            for (int64_t j = 0; j < r->n; j++) row[r->index[j]] = (double)((const int *)L->record_scratch)[j];
    }
    s->rows++;
    return 0;
}

/* The ops at one tick; returns the failing status or 0. */
static int run_tick(const CosimLoop *L, CosimState *s, int64_t j, int64_t tick) {
    const double t = (double)tick * L->dt;
    for (int64_t o = L->op_start[j]; o < L->op_start[j + 1]; o++) {
        const int code = L->ops[2 * o], i = L->ops[2 * o + 1];
        int status = 0;
        switch (code) {
        case COSIM_STEP:
            status = L->do_step[i](L->components[i], t, (double)L->step_ticks[i] * L->dt, 1);
            if (status > 1) return fail(s, status, code, i, -1, tick);
            break;
        case COSIM_SET:
            for (int64_t g = L->set_start[i]; g < L->set_start[i + 1]; g++)
                if ((status = set_group(&L->sets[g])) > 1) return fail(s, status, code, i, g, tick);
            break;
        case COSIM_GET:
            for (int64_t g = L->get_start[i]; g < L->get_start[i + 1]; g++)
                if ((status = get_group(&L->gets[g])) > 1) return fail(s, status, code, i, g, tick);
            break;
        case COSIM_RECORD:
            if (record_row(L, s, tick)) return s->status;
            break;
        default:
            return fail(s, 3, code, i, -1, tick); /* a corrupt table: refuse rather than guess */
        }
    }
    return 0;
}

void cosim_struct_sizes(int64_t sizes[3]) {
    sizes[0] = (int64_t)sizeof(CosimTransfer);
    sizes[1] = (int64_t)sizeof(CosimLoop);
    sizes[2] = (int64_t)sizeof(CosimState);
}

int cosim_record(const CosimLoop *L, CosimState *s, int64_t tick) { return record_row(L, s, tick); }

int64_t cosim_run_periods(const CosimLoop *L, int64_t c0, int64_t c1, double max_wall, CosimState *s) {
    const double deadline = max_wall > 0.0 ? wall_seconds() + max_wall : 0.0;
    s->status = 0;
    s->op = -1;
    s->instance = -1;
    s->group = -1;
    for (int64_t c = c0; c < c1; c++) {
        const int64_t base = c * L->period;
        if (c > c0 && max_wall > 0.0 && wall_seconds() >= deadline) {
            s->tick = base;
            return c;
        }
        for (int64_t j = 0; j < L->n_offsets; j++) {
            const int64_t tick = base + L->offsets[j];
            if (tick >= L->stop_ticks) {
                s->tick = L->stop_ticks;
                return c1;
            }
            if (run_tick(L, s, j, tick)) return c;
        }
    }
    s->tick = c1 * L->period < L->stop_ticks ? c1 * L->period : L->stop_ticks;
    return c1;
}
